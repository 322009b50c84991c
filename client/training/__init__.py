"""Training the FU recogniser (development work: `lipsynch train`, the `train` extra's PyTorch).

Nothing here is imported at run time: a call needs only `phone_net` and its weights.
"""
