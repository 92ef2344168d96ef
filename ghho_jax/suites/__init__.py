"""The evaluation suites behind ``ghho-dwa eval``, each a module with ``main(argv=None) -> int``
(also ``python -m ghho_jax.suites.NAME``): :mod:`~ghho_jax.suites.global_tables` (Tables 4-7 of
the paper) and :mod:`~ghho_jax.suites.nav_suites` (the navigation suites). They use the public API
and the bundled maps only, so they run wherever the package is installed; ``eval/`` in the
repository holds thin scripts over them."""
