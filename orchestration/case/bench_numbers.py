"""The benchmark figures docs/benchmarks.md quotes: kept by the benchmarks' ``--json``
and written into the page's generated blocks by ``python -m orchestration.case.docs_numbers``.

Two halves, so that the file a benchmark writes and the text made from it are defined
in one place:

- the benchmarks' side: :class:`Run`, started with the benchmark: :func:`machine` (what
  the figures were measured on), how busy other work kept the machine meanwhile, and
  the atomic write of a ``--json FILE``;
- the pages' side: :func:`blocks`, the generated blocks ``closed-loop-benchmarks``
  and ``campaign-benchmarks`` of docs/benchmarks.md, from the kept files
  (:data:`FILES`).

Each kept file is one JSON object: the benchmark's figures (every one it prints) and
``"machine"``, the machine and the run: CPU model, cores, 1-minute load average at the
start, Python, numpy and numba versions, the UTC date, the git commit and the tracked
files that differed from it, the command line, and the share of the CPU other
processes took and the hypervisor stole while it ran.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
#: The kept files, in ``docs/benchmarks/``, by benchmark and controller.
FILES = {("closed_loop", "robust"): "closed_loop_robust.json",
         ("closed_loop", "paper"): "closed_loop_paper.json",
         ("campaign", "robust"): "campaign_robust.json",
         ("campaign", "paper"): "campaign_paper.json"}
CONTROLLERS = {"robust": "`robust` (with its thermocouple check)", "paper": "`paper`"}
#: The issue's targets (the benchmarks' docstrings).
CLOSED_LOOP_TARGET_S = 3.5
CAMPAIGN_TARGET_PER_S = 240.0


# --- the benchmarks' side ---------------------------------------------------------------

def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "--no-optional-locks", *args], cwd=REPO,
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def command_line(argv: list[str] | None = None) -> str:
    """The benchmark's command as typed from the repository root
    (``python benchmarks/NAME.py ARGS``)."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0])
    try:
        script = script.resolve().relative_to(REPO)
    except ValueError:
        pass
    return shlex.join(["python", str(script), *argv[1:]])


def machine(argv: list[str] | None = None) -> dict:
    """What a benchmark runs on, for its kept file: CPU model (``/proc/cpuinfo``), cores,
    1-minute load average, Python/numpy/numba versions, UTC date, git commit, the
    tracked files that differ from it (``git diff --name-only HEAD``), and the command
    line."""
    import numpy

    try:
        import numba
        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    changed = _git("diff", "--name-only", "HEAD")
    return {"cpu": _cpu_model(), "cores": os.cpu_count(),
            "load_average_1min": round(os.getloadavg()[0], 2),
            "python": platform.python_version(), "numpy": numpy.__version__,
            "numba": numba_version,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "commit": _git("rev-parse", "HEAD"),
            "changed_files": None if changed is None else changed.splitlines(),
            "command": command_line(argv)}


def _cpu_jiffies() -> tuple[int, int] | None:
    """All CPUs' busy and stolen time since boot [clock ticks] (``/proc/stat``)."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields
    return user + nice + system + irq + softirq, steal


def _own_cpu_s() -> float:
    import resource

    return sum(resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
               for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))


class Run:
    """One benchmark run: :attr:`machine` taken at the start (:func:`machine`), and how
    busy the machine was with other work until :meth:`write`."""

    def __init__(self, argv: list[str] | None = None):
        self.machine = machine(argv)
        self._start = (time.monotonic(), _cpu_jiffies(), _own_cpu_s())

    def others(self) -> dict:
        """Since the start: the CPU time other processes took and the time the hypervisor
        stole, each as a percentage of all cores' wall time (None without /proc/stat)."""
        t0, jiffies0, own0 = self._start
        jiffies = _cpu_jiffies()
        if jiffies is None or jiffies0 is None:
            return {"others_cpu_pct": None, "steal_pct": None}
        tick, wall = os.sysconf("SC_CLK_TCK"), (time.monotonic() - t0) * (os.cpu_count() or 1)
        busy = (jiffies[0] - jiffies0[0]) / tick - (_own_cpu_s() - own0)
        return {"others_cpu_pct": round(max(0.0, 100 * busy / wall), 1),
                "steal_pct": round(100 * (jiffies[1] - jiffies0[1]) / tick / wall, 1)}

    def write(self, path: Path, figures: dict) -> dict:
        """Write ``figures`` plus ``"machine"`` (the start's :attr:`machine` and
        :meth:`others`) to ``path`` as JSON, through a temporary file beside it and one
        ``os.replace``: a reader (or an interrupted benchmark) never sees half a file.
        Returns what was written."""
        from turbineshell.files import replaced_atomically

        kept = {**figures, "machine": {**self.machine, **self.others()}}
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with replaced_atomically(path) as tmp:
            tmp.write_text(json.dumps(kept, indent=2) + "\n")
        return kept


# --- the pages' side --------------------------------------------------------------------

def read_figures(path: Path) -> dict:
    """A kept file; a missing or unreadable one stops ``docs_numbers`` with exit 2."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        print(f"docs_numbers: error: cannot read {path}: {err}", file=sys.stderr)
        raise SystemExit(2) from None


_SHARED = ("cpu", "cores", "python", "numpy", "numba", "commit", "changed_files")


def _measured(runs: dict[str, dict]) -> str:
    """Where and when the kept files were measured: what they share once, then each
    file's date, load and command."""
    machines = {name: figures["machine"] for name, figures in runs.items()}
    first = next(iter(machines.values()))
    shared = [k for k in _SHARED if all(m.get(k) == first.get(k) for m in machines.values())]

    def described(m: dict, keys) -> list[str]:
        parts = []
        if "cpu" in keys:
            parts.append(m["cpu"] + (f" ({m['cores']} cores)" if "cores" in keys else ""))
        parts += [f"{label} {m[k]}" for k, label in (("python", "Python"), ("numpy", "numpy"),
                                                      ("numba", "numba")) if k in keys]
        if "commit" in keys:
            changed = m.get("changed_files") or []
            parts.append(f"commit {(m['commit'] or 'unknown')[:10]}" + (
                "" if not changed or "changed_files" not in keys else
                " plus uncommitted changes to " + (", ".join(changed) if len(changed) <= 3
                                                   else f"{len(changed)} files")))
        return parts

    lines = ["Measured on " + ", ".join(described(first, shared)) + ":", ""]
    for name, m in machines.items():
        others = ("" if m.get("others_cpu_pct") is None else
                  f"; while it ran other processes took {m['others_cpu_pct']:.0f} % of the "
                  f"CPU, the hypervisor stole {m['steal_pct']:.0f} %")
        own = described(m, [k for k in _SHARED if k not in shared])
        lines.append(f"- `{name}`: {m['date'][:16].replace('T', ' ')} UTC, "
                     + "".join(f"{part}, " for part in own)
                     + f"load {m['load_average_1min']:.2f} at the start{others}: "
                     f"`{m['command']}`")
    return "\n".join(lines)


def closed_loop_block(robust: dict, paper: dict) -> str:
    """docs/benchmarks.md's table of ``bench_closed_loop.py``: best and median of the runs
    through the FMUs, µs per step, and the same loop in process."""
    hours = robust["hours"]
    lines = [f"A {hours:g} h cooldown at a {robust['dt_s']:g} s step "
             f"({robust['steps']:,} steps), no fault, through the three FMUs (issue "
             f"target: at most {CLOSED_LOOP_TARGET_S:g} s), and the same loop in "
             "process on the core:", "",
             "| controller | FMUs: best | median | runs | µs per step (best) | "
             "in-process core loop |", "|---|---|---|---|---|---|"]
    for name, f in (("robust", robust), ("paper", paper)):
        lines.append(f"| {CONTROLLERS[name]} | {f['best_s']:.2f} s | {f['median_s']:.2f} s | "
                     f"{f['repeats']} | {f['us_per_step']:.0f} | {f['in_process_s']:.2f} s |")
    lines += ["", _measured({FILES["closed_loop", c]: f for c, f in
                             (("robust", robust), ("paper", paper))})]
    return "\n".join(lines)


def campaign_block(robust: dict, paper: dict) -> str:
    """docs/benchmarks.md's table of ``bench_campaign.py``: throughput, peak memory, the
    kernel products' floating-point rate beside numpy's, and the speed-up over the FMUs."""
    lines = [f"The {robust['scenarios']:,} combinations of 1-4 failed heaters "
             f"(`campaigns/k1-4.toml`), each under its own variability draw, "
             f"{robust['hours']:g} h at {robust['dt_s']:g} s (issue target: at least "
             f"{CAMPAIGN_TARGET_PER_S:g} cooldowns/s):", "",
             "| controller | run | cooldowns/s | peak RSS: parent / largest child | "
             "kernel products | of numpy's dense matmul | one FMU run | speed-up over the FMUs |",
             "|---|---|---|---|---|---|---|---|"]
    for name, f in (("robust", robust), ("paper", paper)):
        lines.append(
            f"| {CONTROLLERS[name]} | {f['elapsed_s']:.1f} s | "
            f"**{f['cooldowns_per_s']:.0f}** | {f['peak_rss_self_mb']:.0f} / "
            f"{f['peak_rss_children_mb']:.0f} MB | {f['batch_gflop_per_s']:.1f} GFLOP/s "
            f"({f['batch_flop']:.3g} flop) | {100 * f['efficiency']:.1f} % of "
            f"{f['matmul_gflop_per_s']:.1f} GFLOP/s | "
            f"{f['fmu_run_s']:.2f} s | ×{f['speedup_over_fmus']:.0f} |")
    both = (("robust", robust), ("paper", paper))
    setups = {n: f"`--scheduler {f['scheduler']}`, {f['workers']} worker"
                 f"{'s' if f['workers'] != 1 else ''}, chunks of {f['chunk_size']:,} scenarios"
              for n, f in both}
    setup = (setups["robust"] if setups["robust"] == setups["paper"] else
             "; ".join(f"{n}: {text}" for n, text in setups.items()))
    parts = "; ".join(
        f"{n}: " + ", ".join(f"{part} {v:,.0f}" for part, v in
                             f["flop_per_scenario_step"].items()) for n, f in both)
    blas = robust.get("matmul_blas") or []
    kernels = ", ".join(f"{b['internal_api']} {b['version']} ({b['architecture']}, "
                        f"{b['num_threads']} threads)" for b in blas) or "not reported"
    unset = robust.get("matmul_unset") or []
    lines += ["", f"Run with {setup}."
              + (f" In the same run the default controller ran at "
                 f"{robust['robust_over_paper']:.2f} of the paper's cooldowns/s."
                 if "robust_over_paper" in robust and robust.get("machine", {}).get("date")
                 == paper.get("machine", {}).get("date") else "")
              + f" Flop per scenario and step, every product the kernel does ({parts}); "
              "at numpy's dense matmul rate they alone would take "
              + " and ".join(f"{f['flop_at_matmul_rate_s']:.1f} s ({n})" for n, f in both)
              + ". The matmul reference (1000³, all threads) ran in a fresh process "
              + (f"without {', '.join(f'`{u}`' for u in unset)}" if unset else
                 "(no BLAS override was set)")
              + f" on {kernels}; with the benchmark's own environment "
              + f"{robust['matmul_as_set_gflop_per_s']:.1f} GFLOP/s"
              + ". The same scenarios one by one through the FMUs: about "
              + " and ".join(f"{f['fmu_all_scenarios_s']:,.0f} s ({n})" for n, f in both)
              + ".", "", _measured({FILES["campaign", n]: f for n, f in both})]
    return "\n".join(lines)


def blocks(folder: Path) -> dict[str, Callable[[], str]]:
    """The generated blocks of the benchmark figures, by name, from the kept files in
    ``folder`` (``docs/benchmarks/``)."""
    def kept(bench: str) -> tuple[dict, dict]:
        return tuple(read_figures(Path(folder) / FILES[bench, c]) for c in ("robust", "paper"))

    return {"closed-loop-benchmarks": lambda: closed_loop_block(*kept("closed_loop")),
            "campaign-benchmarks": lambda: campaign_block(*kept("campaign"))}
