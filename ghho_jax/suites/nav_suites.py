"""Navigation suites: random scenarios on several maps, and the named scenarios, for every planner.

    python -m ghho_jax.suites.nav_suites random --maps paper-50 movingai:room-32-32-4 \
        --n 1000 --seed0 10000 --planners ghho-dwa-replan ghho-dwa dwa --profile qbot2e
    python -m ghho_jax.suites.nav_suites named --seeds 100 --seed0 1000 --profile paper
    python -m ghho_jax.suites.nav_suites named --seeds 20 --backend native
    python -m ghho_jax.suites.nav_suites table docs/results/nav --docs
    python -m ghho_jax.suites.nav_suites classes docs/results/nav --png docs/results/nav_classes.png
    python -m ghho_jax.suites.nav_suites merge results/nav results/c1000 results/c1025 ...

(``eval/nav_suites.py`` in the repository runs this module with the same arguments; ``ghho-dwa
eval navigation|physics`` runs it with those of ``ghho_jax.cli.EVAL_SUITES``.) ``--maps`` takes
built-in names, bundled MovingAI names (``movingai:NAME``) or map files.

Each (map or scenario, planner) batch is written to ``--out`` (default ``results/nav``) as one
JSON file: the per-episode rows (with ``time_over_optimum`` = time to goal over the any-angle
optimum's length / v_max, the optimum keeping the robot radius), the summary (rates with Wilson
intervals; scenarios whose unknown boxes leave no way are counted apart), the scenarios that
could not be made, the config, the seeds and the package versions. A batch whose file exists is
not run again (delete it to rerun). The table printed at the end is ``docs``-ready markdown.
``merge OUT DIR...`` joins the files of one batch run in chunks of seeds (``--seed0``/``--seeds``
or ``--n`` per chunk, each chunk in its own folder) into one file per batch in ``OUT``.
``--true-optimum`` (or ``true-optimum FILE...`` on stored files) also gives every episode the
time over the optimum on the true map, unknown boxes included (``time_over_true_optimum``;
the table shows its median as "true map"): the known map's optimum ignores the detours that the
boxes force on anyone, the true map's is the shortest way that exists.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shlex
import sys
import time

from ghho_jax.errors import InputError, exit_with_one_line_errors
from ghho_jax.maps import MOVINGAI_PREFIX


def _write(path: pathlib.Path, payload: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, default=float))
    os.replace(tmp, path)


def suite_map(m: str):
    """The grid map of a ``--maps`` entry (built-in name, ``movingai:NAME`` or file)."""
    from ghho_jax.maps import builtin_names, builtin_scenario, load_map

    return builtin_scenario(m).grid_map if m in builtin_names() else load_map(m)


def suite_name(m: str) -> str:
    """The suite name (batch file prefix) of a ``--maps`` entry: the map's stem."""
    return pathlib.Path(m.removeprefix(MOVINGAI_PREFIX)).stem


def batch_tag(name: str, planner: str, profile: str, backend: str) -> str:
    """A batch file's name (without ``.json``): suite, planner, robot, backend."""
    return f"{name}__{planner}__{profile}__{backend}".replace("/", "_")


def run_batch(name: str, scenarios, seeds, planner: str, args, out: pathlib.Path,
              failed=()) -> dict:
    """One (suite, planner) batch through :func:`ghho_jax.evaluate`, written as one JSON file
    (its ``command``: ``args.command`` when :func:`main` set it, else ``sys.argv``)."""
    from ghho_jax import evaluate
    from ghho_jax.nav.navigate import GLOBAL_ALGOS

    tag = batch_tag(name, planner, args.profile, args.backend)
    path = out / f"{tag}.json"
    if path.exists():
        return json.loads(path.read_text())
    overrides = json.loads(args.set) if args.set else {}
    gset = json.loads(args.global_set) if args.global_set else {}
    t0 = time.perf_counter()
    ev = evaluate(scenarios, planner, seeds, profile=args.profile, backend=args.backend,
                  overrides=overrides, global_algo=args.global_algo, global_config=gset or None,
                  traces=args.backend != "kinematic", devices=args.devices,
                  true_optimum=args.true_optimum)
    ev_json = ev.to_json()
    payload = {"name": name, "global_algo": args.global_algo or GLOBAL_ALGOS.get(planner),
               "overrides": overrides, "global_config": gset, **ev_json,
               "episodes": ev_json["rows"],
               "scenarios_not_made": list(failed), "wall_s": time.perf_counter() - t0,
               "note": ev.result.note,
               "command": getattr(args, "command", None) or " ".join(sys.argv)}
    payload.pop("rows")
    _write(path, payload)
    return payload


def table(payloads: list[dict]) -> str:
    lines = ["| suite | planner | robot, backend | reached | collisions: at fault; other contacts | no way "
             "| failure classes | median time / optimum | gap median / p1 (m) | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    machines: list[str] = []
    for p in payloads:
        s = p["summary"]
        mark = ""
        if p.get("machine"):
            if p["machine"] not in machines:
                machines.append(p["machine"])
            mark = " " + "‡" * (machines.index(p["machine"]) + 1)
        lo, hi = s["reached_ci95"]
        distinct = s.get("distinct_episodes", s["rated"])
        same = f" ({distinct} distinct)" if distinct < s["rated"] else ""
        touch = f"; {s['contacts']} not at fault" if s.get("contacts") else ""
        tto = (s.get("time_over_optimum") or {}).get("median")
        ttt = (s.get("time_over_true_optimum") or {}).get("median")
        true = f" (true map {ttt:.3f})" if ttt is not None else ""
        gap = s.get("gap") or {}
        classes = ", ".join(f"{k} {v}" for k, v in s["classes"].items() if k != "reached")
        who = f"| {p['name']} | {p['planner']} | {p.get('profile')}, {p.get('backend')} "
        lines.append(
            f"{who}| {s['reached']}/{s['rated']} = "
            f"{100 * (s['reached_rate'] or 0):.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]{same} | "
            f"{s['collision']} ({100 * (s['collision_rate'] or 0):.2f}%){touch} | {s['no_way_scenarios']} | "
            f"{classes or '-'} | {tto:.3f}{true} | {gap.get('median', float('nan')):.3f} / "
            f"{gap.get('p1', float('nan')):.3f} | {p['wall_s']:.0f}{mark} |"
            if tto is not None else
            f"{who}| {s['reached']}/{s['rated']}{same} | {s['collision']}{touch} | "
            f"{s['no_way_scenarios']} | {classes or '-'} | - | - | {p['wall_s']:.0f}{mark} |")
    if machines:
        lines += [""] + [f"{'‡' * (i + 1)} wall time on: {m}" for i, m in enumerate(machines)]
    return "\n".join(lines)


MARKERS = {"README.md": ("<!-- nav-table:start (eval/nav_suites.py) -->", "<!-- nav-table:end -->"),
           "docs/benchmarks.md": ("<!-- nav-table:start -->", "<!-- nav-table:end -->")}


def tables(argv) -> int:
    """``table DIR [DIR ...] [--docs] [--by-folder]``: the table of every batch file in the
    folders (sorted by suite, then planner); ``--docs`` also writes it between the markers of
    README.md and docs/benchmarks.md (run from the repository root); ``--by-folder`` names each
    row's folder (one folder per setting compared)."""
    ap = argparse.ArgumentParser(prog="nav_suites table")
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--docs", action="store_true")
    ap.add_argument("--by-folder", action="store_true",
                    help="prefix each suite with its folder's name (comparing settings)")
    args = ap.parse_args(argv)
    payloads = _load(args.dirs)
    if args.by_folder:
        payloads = [dict(p, name=f"{pathlib.Path(p['source']).parent.name}: {p['name']}")
                    for p in payloads]
        payloads.sort(key=lambda p: (p["profile"], p["name"].split(": ")[1], p["name"]))
    lines = [table(payloads), "",
             "Rows: " + "; ".join(f"`{c}`" for c in _commands(payloads))]
    text = "\n".join(lines)
    print(text)
    if args.docs:
        for doc, (a, b) in MARKERS.items():
            path = pathlib.Path(doc)
            if not path.exists() or a not in path.read_text():
                raise InputError("--docs", doc, f"no {a} marker here (run from the repository root)")
            body = path.read_text()
            i, j = body.index(a) + len(a), body.index(b)
            path.write_text(body[:i] + "\n" + text + "\n" + body[j:])
    return 0


def _commands(payloads: list[dict]) -> list[str]:
    """The batch files' commands, those that differ only in ``--scenarios`` joined into one."""
    groups: dict[tuple, list[str]] = {}
    for p in payloads:
        toks = _tokens(p.get("command"))
        names, rest, i = [], [], 0
        while i < len(toks):
            if toks[i] == "--scenarios":
                i += 1
                while i < len(toks) and not toks[i].startswith("--"):
                    names.append(toks[i])
                    i += 1
                continue
            rest.append(toks[i])
            i += 1
        got = groups.setdefault(tuple(rest), [])
        got += [n for n in names if n not in got]
    return sorted(shlex.join(list(k) + (["--scenarios", *v] if v else [])) for k, v in groups.items())


def _load(dirs, sort: bool = True) -> list[dict]:
    payloads = []
    for d in dirs:
        folder = pathlib.Path(d)
        if not folder.is_dir():
            raise InputError("dir", d, "not a folder")
        for f in sorted(folder.glob("*.json")):
            p = json.loads(f.read_text())
            if "summary" in p and "planner" in p:
                p.setdefault("source", str(f))
                payloads.append(p)
    if not payloads:
        raise InputError("dirs", list(dirs), "no batch files (*.json) in them")
    if sort:
        payloads.sort(key=lambda p: (p["name"], p["profile"], p["backend"], p["planner"]))
    return payloads


def _tokens(cmd: str | None) -> list[str]:
    try:
        return shlex.split(cmd or "?")
    except ValueError:
        return [cmd or "?"]


def _whole_command(cmd: str, seeds: list[int], out: str) -> str:
    """The one command equivalent to the chunks (episodes do not depend on the batch): the first
    chunk's, with the whole seed range and the merged folder."""
    lo, n = min(seeds), max(seeds) - min(seeds) + 1
    new = {"--seeds": n, "--n": n, "--seed0": lo, "--out": out}
    toks = _tokens(cmd)
    for i in range(len(toks) - 1):
        if toks[i] in new:
            toks[i + 1] = str(new[toks[i]])
    return shlex.join(toks)


def merge(argv) -> int:
    """``merge OUT DIR [DIR ...]``: the batch files of the same (suite, planner, robot, backend)
    in the folders, run as chunks of seeds, joined into one file each in ``OUT``: episodes and
    seeds concatenated (in folder order), the summary recomputed from the joined rows, wall
    times and timings summed, the chunks' commands kept. A seed that occurs in two chunks is an error."""
    from ghho_jax.nav.stats import summarise

    ap = argparse.ArgumentParser(prog="nav_suites merge")
    ap.add_argument("out")
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--machine", default=None, help="where the chunks ran (kept in the file)")
    args = ap.parse_args(argv)
    groups: dict[str, list[dict]] = {}
    for p in _load(args.dirs, sort=False):
        tag = batch_tag(p["name"], p["planner"], p["profile"], p["backend"])
        groups.setdefault(tag, []).append(p)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for tag, parts in groups.items():
        seeds = [s for p in parts for s in p["seeds"]]
        if len(set(seeds)) != len(seeds):
            raise InputError("dirs", list(args.dirs), f"{tag}: a seed occurs in two chunks")
        rows = [r for p in parts for r in p["episodes"]]
        merged = {**parts[0], "seeds": seeds, "episodes": rows, "summary": summarise(rows),
                  "wall_s": sum(p["wall_s"] for p in parts),
                  "timings": {k: sum(p.get("timings", {}).get(k, 0.0) for p in parts)
                              for k in parts[0].get("timings", {})},
                  "scenarios_not_made": [f for p in parts for f in p.get("scenarios_not_made", [])],
                  "command": _whole_command(parts[0].get("command", "?"), seeds, args.out),
                  "chunk_commands": [p.get("command", "?") for p in parts]}
        if args.machine:
            merged["machine"] = args.machine
        merged.pop("source", None)
        _write(out / f"{tag}.json", merged)
        print(f"{tag}: {len(parts)} chunks, {len(rows)} episodes")
    return 0


def true_optimum(argv) -> int:
    """``true-optimum FILE [FILE ...]``: add each episode's ``true_optimum`` and
    ``time_over_true_optimum`` (:func:`ghho_jax.api.add_true_optimum`) to stored batch files,
    the scenarios made again from the file's own command (the same seeds make the same
    scenarios), and the summary recomputed."""
    from ghho_jax.api import add_true_optimum, optimum_length
    from ghho_jax.nav.stats import summarise
    from ghho_jax.scenarios import get_scenario, random_scenario

    ap = argparse.ArgumentParser(prog="nav_suites true-optimum")
    ap.add_argument("files", nargs="+")
    for f in ap.parse_args(argv).files:
        path = pathlib.Path(f)
        p = json.loads(path.read_text())
        cmd = _tokens(p.get("command"))
        given = build_parser().parse_known_args(cmd[cmd.index("random") if "random" in cmd else
                                                   cmd.index("named"):])[0]
        cfg = p["config"]["dwa"]
        if given.suite == "random":
            m = next((m for m in given.maps if suite_name(m) == p["name"]), None)
            if m is None:
                raise InputError("file", f, f"its command has no map named {p['name']}")
            gm = suite_map(m)
            scen = lambda seed: random_scenario(gm, seed, n_unknown=given.unknown,
                                                n_moving=given.moving, profile=given.profile)
        else:
            named = get_scenario(p["name"])
            scen = lambda seed: named
        lengths: dict[int, float | None] = {}
        for row in p["episodes"]:
            key = row["seed"] if given.suite == "random" else 0
            if key not in lengths:
                lengths[key] = optimum_length(scen(row["seed"]), cfg["radius"], true_map=True)
            add_true_optimum(row, lengths[key], cfg["v_max"])
        p["summary"] = summarise(p["episodes"])
        _write(path, p)
        print(f"{path}: {len(p['episodes'])} episodes, median time over the true-map optimum "
              f"{(p['summary'].get('time_over_true_optimum') or {}).get('median')}")
    return 0


def classes_figure(argv) -> int:
    """``classes DIR [DIR ...] --png FILE``: one stacked bar per batch file, its episodes split by
    failure class (:data:`ghho_jax.dwa.controller.FAILURES`), as a figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ghho_jax.dwa.controller import FAILURES

    ap = argparse.ArgumentParser(prog="nav_suites classes")
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--png", required=True)
    args = ap.parse_args(argv)
    payloads = _load(args.dirs)
    labels = [f"{p['name']} | {p['planner']} | {p['profile']}, {p['backend']}" for p in payloads]
    fig, ax = plt.subplots(figsize=(11, 0.32 * len(payloads) + 1.6))
    left = [0.0] * len(payloads)
    colours = plt.get_cmap("tab10")
    for k, cls in enumerate(FAILURES):
        frac = []
        for p in payloads:
            n = max(sum(p["summary"]["classes"].values()), 1)
            frac.append(p["summary"]["classes"].get(cls, 0) / n)
        if any(frac):
            ax.barh(labels, frac, left=left, color=colours(k), label=cls)
            left = [a + b for a, b in zip(left, frac)]
    ax.invert_yaxis()
    ax.set_xlabel("fraction of the episodes")
    ax.set_xlim(0, 1)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=5, fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    fig.tight_layout()
    out = pathlib.Path(args.png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(out)
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["table"]:
        return tables(argv[1:])
    if argv[:1] == ["classes"]:
        return classes_figure(argv[1:])
    if argv[:1] == ["merge"]:
        return merge(argv[1:])
    if argv[:1] == ["true-optimum"]:
        return true_optimum(argv[1:])
    args = build_parser().parse_args(argv)
    return run(args, argv)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("suite", choices=["random", "named", "table", "classes", "merge",
                                      "true-optimum"],
                    help="table DIR... [--docs]: the table of the batch files in the folders; "
                         "classes DIR... --png FILE: their failure classes as a figure; "
                         "merge OUT DIR...: chunks of one batch joined; true-optimum FILE...: "
                         "the true-map optimum added to stored batch files")
    ap.add_argument("--maps", nargs="+", default=["paper-50"], help="random: built-in names or map files")
    ap.add_argument("--n", type=int, default=100, help="random: scenarios per map")
    ap.add_argument("--seed0", type=int, default=10000, help="first scenario / GHHO seed")
    ap.add_argument("--seeds", type=int, default=20, help="named: GHHO seeds per scenario")
    ap.add_argument("--scenarios", nargs="+", default=None, help="named: which (default all)")
    ap.add_argument("--unknown", type=int, default=3)
    ap.add_argument("--moving", type=int, default=2)
    ap.add_argument("--planners", nargs="+", default=["ghho-dwa-replan", "ghho-dwa", "dwa"])
    ap.add_argument("--profile", default="paper", choices=["paper", "qbot2e"])
    ap.add_argument("--backend", default="kinematic", choices=["kinematic", "native", "mjx"])
    ap.add_argument("--global-algo", default=None)
    ap.add_argument("--set", default=None, help="JSON object of controller / DWA overrides")
    ap.add_argument("--global-set", default=None,
                    help="JSON object of global-planner config overrides (e.g. GHHO options)")
    ap.add_argument("--devices", type=int, default=None)
    ap.add_argument("--out", default="results/nav")
    ap.add_argument("--true-optimum", action="store_true",
                    help="also the time over the optimum on the true map (unknown boxes included)")
    return ap


def run(args, argv) -> int:
    # the command that reproduces the batch files
    args.command = "python -m ghho_jax.suites.nav_suites " + shlex.join(argv)
    from ghho_jax.batch import deterministic_gpu_ops, use_cpu_cores
    from ghho_jax.compile_cache import enable
    from ghho_jax.scenarios import get_scenario, random_scenarios, scenario_names

    use_cpu_cores()     # one JAX device per CPU core, as the CLI does
    deterministic_gpu_ops()   # as the CLI does
    enable()            # compiled programs kept across runs, as the CLI does
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    payloads = []
    if args.suite == "random":
        for m in args.maps:
            gm = suite_map(m)
            made, failed = random_scenarios(gm, range(args.seed0, args.seed0 + args.n),
                                            n_unknown=args.unknown, n_moving=args.moving,
                                            profile=args.profile)
            name = suite_name(m)
            for planner in args.planners:
                payloads.append(run_batch(name, made, [sc.seed for sc in made], planner, args, out,
                                          failed))
                print(table(payloads[-1:]).splitlines()[-1], flush=True)
    else:
        names = args.scenarios or scenario_names()
        seeds = list(range(args.seed0, args.seed0 + args.seeds))
        for name in names:
            sc = get_scenario(name)
            for planner in args.planners:
                payloads.append(run_batch(name, [sc] * len(seeds), seeds, planner, args, out))
                print(table(payloads[-1:]).splitlines()[-1], flush=True)
    print()
    print(table(payloads))
    return 0


if __name__ == "__main__":
    exit_with_one_line_errors(main)
