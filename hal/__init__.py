"""Hardware abstraction: one small interface to servo drives and encoders, one module per link kind.

Counts live here and only here: feedback is converted to motor-shaft radians once, commands from
newton-metres (or radians, for position-mode links) to drive units once.
"""
