"""Blender side: thin operators, the Python API, the demo scene and the data adapter."""
