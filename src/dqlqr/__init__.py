"""dqlqr: dual quaternion linear-quadratic optimal trajectory tracking for robot arms."""

from dqlqr.errors import DqlqrError

__version__ = "0.1.0"
__all__ = ["DqlqrError", "__version__"]
