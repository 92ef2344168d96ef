"""Tables 4-7 of the paper (global planners): runs :mod:`ghho_jax.suites.global_tables` (its
docstring has the columns and the files it writes), default output ``results/global``. The
repository's files are written with ``--out docs/results``:

    .venv/bin/python eval/global_tables.py --out docs/results --readme   # 30 runs, Table 3 settings
    .venv/bin/python eval/global_tables.py --quick         # smoke test (few runs, small budget)
    .venv/bin/python eval/global_tables.py --devices 4     # seeds sharded over 4 JAX devices

The same as ``ghho-dwa eval global`` / ``python -m ghho_jax.suites.global_tables``.
"""
from ghho_jax.errors import exit_with_one_line_errors
from ghho_jax.suites.global_tables import main

if __name__ == "__main__":
    exit_with_one_line_errors(main)
