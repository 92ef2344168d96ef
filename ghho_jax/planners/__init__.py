"""Population-based global planners: "hho", "ghho", "ghho+", "de", "random", "ssa", "aco",
"aco_ga". Each module defines its ``plan`` functions; :mod:`ghho_jax.registry` names them and
:func:`ghho_jax.planning.get_planner` finds them. Importing this package imports no planner."""
