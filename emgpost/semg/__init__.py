"""The sEMG chain: raw armband EMG to the stiffness index σ on the pose clock (paper sec. II).

Imports only the face.
"""
