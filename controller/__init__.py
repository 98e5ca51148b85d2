"""SCARA motion-control firmware: pure, deterministic, no I/O and no wall clock.

Nothing here imports ``hal``, ``sim_backend`` or ``tools``.  Units are SI (motor-shaft
radians, seconds, newton-metres) except where a name says otherwise (``*_counts``).
"""
