"""Identification of a plant's dynamic parameters and friction from encoders and commanded torque.

``cosim identify SCENARIO`` runs an optimised Fourier excitation on the scenario's plant,
estimates the base parameters from the momentum form of the dynamics by least squares,
maps them to a physically consistent robot file with friction, and validates it on a
second trajectory (:mod:`.procedure`; files in :mod:`.report`).
"""
