"""numba kernels of the fast path, one module per stage; each is tested equal to the numpy
reference it replaces (the switch is :mod:`qpvfs.compiled`)."""
