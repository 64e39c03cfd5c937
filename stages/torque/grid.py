"""Index arithmetic of decimated outputs on the global sample grid."""


def grid_range(start: int, stop: int, period: int) -> tuple[int, int]:
    """Output indices (first, stop) of the input samples ``start..stop`` with ``index % period == 0``."""
    return -(-start // period), -(-stop // period)
