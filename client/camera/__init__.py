"""The sender's camera: frames in, expression parameters and head pose out, never a picture.

    frames.py      frames from a camera device or a recording (PyAV), with their times
    tracker.py     MediaPipe's face mesh on one frame: the landmarks of the one face, or why not
    pose.py        head yaw, pitch and roll: a rigid fit of the landmarks to a canonical face
    expression.py  landmarks to expression weights, against the caller's neutral face
    envelopes.py   weights over time to expression events the wire carries (change-only)
    source.py      the thread that paces, tracks and estimates
    process.py     that thread in a process of its own beside the call (what the call runs)

Only the weights and the pose leave this folder; the frames stay in the thread that read them.
"""
