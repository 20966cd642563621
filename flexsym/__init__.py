"""flexsym: rest-to-rest motion of a one-link flexible arm without residual vibration."""

from flexsym.errors import InputError

__all__ = ["InputError"]
__version__ = "0.1.0"
