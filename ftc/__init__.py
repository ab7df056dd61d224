"""ftc: a physics-backed validation suite for fault-tolerant tracking control.

The system is the adaptive PID fault-tolerant tracking controller of Elouni, Hamdi,
Rabaoui and BenHadj Braiek for Takagi-Sugeno fuzzy systems, applied to a single-link
flexible joint robot, run against a MuJoCo model of that robot.
"""

__version__ = "0.1.0"

# the kinds of error, each with its exit status (ftc.errors); FTCError itself is bad input
from ftc.errors import (
    DesignError,
    FTCError,
    InputError,
    InternalError,
    OutputError,
)

__all__ = [
    "DesignError",
    "FTCError",
    "InputError",
    "InternalError",
    "OutputError",
    "__version__",
]
