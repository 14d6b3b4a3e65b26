"""The notebooks' studies: the budget curve, the one-switch study (fidelity), the mechanism ladders, the profile's
estimate and the single runs of ``unav train``.

The highest stage of :mod:`unav_core.study`: it may import every stage below.
"""
