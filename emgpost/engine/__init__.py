"""The fit (paper sec. III, Algorithm 1): the N search, the constrained solve, verification, time laws and metrics.

Imports only the face.
"""
