"""Taichi kernels of tinav: one module per concern, each with a plain-numpy reference in the tests."""
