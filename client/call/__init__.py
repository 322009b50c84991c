"""One participant of a call: the sender and receiver pipelines, their network
adapter, expression sources and latency measurement."""
