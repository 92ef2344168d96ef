"""Population-based global planners; importing this package registers them with
:mod:`ghho_jax.planning`: "hho", "ghho", "ssa" (this package) and "aco", "aco_ga" (if present)."""
from ghho_jax.planners import de, ghho, hho, ssa  # noqa: F401

try:
    from ghho_jax.planners import aco  # noqa: F401
except ImportError:
    pass
try:
    from ghho_jax.planners import aco_ga  # noqa: F401
except ImportError:
    pass
