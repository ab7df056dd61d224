"""ftc: a physics-backed validation suite for fault-tolerant tracking control.

The system is the adaptive PID fault-tolerant tracking controller of Elouni, Hamdi,
Rabaoui and BenHadj Braiek for Takagi-Sugeno fuzzy systems, applied to a single-link
flexible joint robot, run against a MuJoCo model of that robot.
"""

__version__ = "0.1.0"


class FTCError(Exception):
    """A user-facing error: the CLI prints its message on one line and exits non-zero."""
