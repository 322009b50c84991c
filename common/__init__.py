"""What both ends of a call must agree on, with no I/O.

The FU inventory (paper Tables 1 and 2), the key-frame and in-between rules
(paper eqs. 1-4), expression blending, the muscle model's parameter names, the
wire messages and the bit-level key-frame codec. Both ends hold the identical
model: that is what makes model-based coding work.
"""
