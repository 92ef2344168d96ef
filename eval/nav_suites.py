"""Navigation suites: random scenarios on several maps, and the named scenarios, for every planner.
Runs :mod:`ghho_jax.suites.nav_suites` (its docstring has the options and the files it writes):

    .venv/bin/python eval/nav_suites.py random --maps paper-50 movingai:room-32-32-4 \
        --n 1000 --seed0 10000 --planners ghho-dwa-replan ghho-dwa dwa --profile qbot2e
    .venv/bin/python eval/nav_suites.py named --seeds 100 --seed0 1000 --profile paper
    .venv/bin/python eval/nav_suites.py named --seeds 20 --backend native

The same as ``python -m ghho_jax.suites.nav_suites ...``; ``ghho-dwa eval navigation|physics`` runs
it with fixed arguments.
"""
from ghho_jax.errors import exit_with_one_line_errors
from ghho_jax.suites.nav_suites import main

if __name__ == "__main__":
    exit_with_one_line_errors(main)
