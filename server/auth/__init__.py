"""Who may join a room: access tokens, the keys that sign them, and the tokens revoked.

`tokens` mints and checks the JWTs (`TokenVerifier`); `keys` reads the key
file the relay and ``lipsynch token`` share; `denylist` is the revoked jtis
(a file or memory), `redis_denylist` the same kept in a Redis set for the
nodes of a cluster (the one user of redis-py here, which it imports only
when it starts); `watched_file` rereads the key file and the denylist file
when they change; `cli` is ``lipsynch token``.
"""
