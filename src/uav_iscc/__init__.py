"""uav-iscc: multi-UAV integrated sensing, communication and edge computing in JAX."""

from uav_iscc import scenarios
from uav_iscc.params import EnvParams

__all__ = ["EnvParams", "scenarios"]
__version__ = "0.1.0"
