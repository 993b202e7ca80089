"""tinav: a GPU-free simulator for Vision-and-Language Navigation in Continuous Environments."""

__version__ = "0.1.0"
