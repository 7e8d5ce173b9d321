"""The 2D simulated backend: a room, simulated people, and `SimRobot` on top of them.

The room is a pymunk world; the people have personas and affect dynamics;
`SimRobot` implements `hardware.Robot` on top of them.

Everything is driven by the shared `Clock` and seeded from the config, so a
session replays exactly for a seed.
"""
