"""Relays sharing rooms through Redis: one node's side of a cluster.

`protocol` is what nodes say to each other and when one counts as gone
(keys, records, batches, liveness), and what the relay's core asks of the
cluster (`Claim`, `Release`, `Forward`); no I/O. `redis_adapter` carries it
out on asyncio (`RedisCluster`: heartbeat, seats, channels, through
redis-py), seeing the core only through the `NodeCore` protocol, so this
folder imports nothing of the relay's own. The cross-node frames take their
own link: `resp`, the few words of Redis's wire protocol they need (no
I/O), and `pubsub`, the raw connections that speak them. Only a cluster
node imports the modules that need redis-py.
"""
