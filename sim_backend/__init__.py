"""Physics of the belt-driven SCARA arm (Tao et al., Eq. 5) and the analysis of physics.

Never imports ``controller``.
"""
