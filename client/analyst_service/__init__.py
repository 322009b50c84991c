"""The analysis service: FUs and expressions for parties that cannot analyse their own voice.

A browser party sends Opus audio but cannot run PocketSphinx, so the
server's operator runs `lipsynch analyst`, which joins the room as an
analyst (`server/core.py` pairs it with the party), decodes that party's
audio, runs the same streaming analysis a Python sender runs, and sends
the party's FU and expression events stamped in the party's media time.

The role on the wire and the command keep the name analyst; the folder is
named for the service, apart from the sender's own analysis (`lipsynch.client.analysis`).
"""
