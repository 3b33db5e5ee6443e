"""flexid: finite-difference flexible manipulator, ARX identification, GA/PSO/DE-tuned PID."""

__version__ = "0.2.0"
