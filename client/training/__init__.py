"""Training the FU recogniser (development work): labelling its speech (`lipsynch label`),
training it (`lipsynch train`, the `train` extra's PyTorch), exporting its weights for the page.

Nothing here is imported at run time: a call needs only `phone_net` and its weights.
"""
