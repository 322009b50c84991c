"""GLSL sources of the face renderer (package data)."""
