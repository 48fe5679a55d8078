"""uav-iscc: multi-UAV integrated sensing, communication and edge computing in JAX."""

from uav_iscc import scenarios
from uav_iscc.design import Design, EnvSpec
from uav_iscc.params import EnvParams

__all__ = ["Design", "EnvParams", "EnvSpec", "scenarios"]
__version__ = "0.1.0"
