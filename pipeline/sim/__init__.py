"""Bench simulators: the physics of the rigs, with the truth the chains are scored against.

These are not stages: they integrate a rig model in time and write a recording whose truth
topics (``/truth/...``) travel in the same file.
"""
