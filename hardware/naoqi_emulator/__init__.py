"""A NAOqi robot emulated over real libqi, for tests and demos without a robot.

The backend (`hardware.naoqi`) never imports it; the emulator serves what a real
Pepper serves, so the backend cannot tell the difference.
"""
