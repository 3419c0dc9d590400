"""Whole-process benchmark: the ``gojax solve`` command against OpenSim's IK tool as a process,
on OpenSim's subject01, with a cold and a warm persistent compilation cache.

    pip install ".[opensim]"                  # OpenSim 4.6 from PyPI (optional: without it, gojax only)
    python benchmarks/bench_process.py        # one trial and a 10-trial session, 3 runs of each
    python benchmarks/bench_process.py --repeats 5 --no-plot
    python benchmarks/bench_process.py --quick                 # 1 run each, a 2-trial SSS,PPS session

Every figure is the wall time of one whole process, from just before it is started to its exit
(``time.perf_counter`` around ``Popen`` and ``os.wait4``): interpreter start, imports, reading the
files, calibration or model loading, compilation or cache reads, solving, writing the results.
The median of ``--repeats`` runs is reported (with min, max, CPU seconds and peak RSS of each
process, from ``wait4``'s rusage). The processes, all on ``../shared/data/opensim_gait2354_subject01``:

* **OpenSim, one trial**: ``python -c`` that imports ``opensim`` and runs
  ``InverseKinematicsTool(SETUP).run()`` on a copy of ``subject01_Setup_IK.xml`` with absolute
  paths, its outputs (.mot and marker-error .sto) in a temporary folder, and its ``time_range``
  set to the whole of ``subject01_walk1.trc`` (151 frames, the frames ``gojax solve`` solves;
  ``--opensim-frames setup`` keeps the setup's 0.4-1.6 s, 73 frames). OpenSim's log level is
  ``--opensim-log`` (error: no line per frame).
* **gojax, one trial**: ``gojax solve subject01_static.trc subject01_walk1.trc --model M --quiet
  --out DIR`` for each of ``--models`` (SSS, PPS), the console script next to
  ``sys.executable``. *Warm cache*: ``GOJAX_CACHE_DIR`` is a folder filled by an untimed warm-up
  run of every command first (the session's compiles the optimised programs, which the warm
  one-trial runs then take; after one-trial commands alone they would run their quick builds:
  ``gojax._tiers``); *cold cache*: every run gets a fresh empty ``GOJAX_CACHE_DIR``
  (what the first run after installing gojax pays; the OS page cache and matplotlib's font
  cache are warm by then).
* **session** of ``--session-trials`` (10) copies of the walk (``t01.trc``, ... in a temporary
  folder, since gojax writes one sub-folder per trial): one ``gojax solve STATIC t01.trc ...
  --model all`` process (``--session-models``), warm cache, against one OpenSim process that runs
  the IK tool on one setup file per trial, one after the other (OpenSim has one model). Unless
  ``--no-plot`` is given, the session runs a second time with ``--no-plot``: the outputs that
  OpenSim's tool writes too (motions and fit, no figures; with them, gojax draws one angles
  figure per trial and model, 70 PNGs, in figure processes beside the solving).

The warm runs of OpenSim and gojax are interleaved (one of each, ``--repeats`` times), so that a
change in the machine's load falls on both. The exit status of every process is recorded: gojax
exits 0 when everything was solved, 3 when some frames or models were not (or fitted
implausibly: the run is timed and listed under "Checks failed"), anything else is a failure
whose run is not timed (its stderr is kept in the JSON). The frames each process solved are read
back from its outputs (gojax's ``summary.json`` files, OpenSim's .mot).

Acceptance figures (issue 15): warm, one trial, gojax SSS and PPS as a ratio to OpenSim
(target <= 2.5); cold, one trial, SSS <= 5 s and PPS <= 8 s; warm session, gojax less time than
OpenSim (with the figures, and with ``--no-plot``). Writes ``benchmarks/results/process.json``
and ``process.md`` (or ``--out DIR``).
Skips with a message when the shared data are absent; without ``opensim`` (it is probed in a
child process) it prints the gojax figures only.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import _harness as h
from _opensim import DATA, MODEL, SETUP, STATIC, TIME_TOL, WALK, setup_copy

QUICK = {"repeats": 1, "session_trials": 2, "session_models": "SSS,PPS"}
#: gojax solve's exit statuses (src/gojax/cli/_outcome.py): 0 all solved, 3 partial; others fail
GOJAX_OK, GOJAX_PARTIAL = 0, 3
#: the issue's targets
TARGET_WARM_RATIO = 2.5
TARGET_COLD_S = {"SSS": 5.0, "PPS": 8.0}
#: the session again with --no-plot: the outputs OpenSim's tool writes too (motions, no figures)
SESSION_NO_PLOT = "gojax session warm no-plot"

OPENSIM_CHILD = """\
import sys
import opensim as osim
osim.Logger.removeFileSink()
osim.Logger.setLevelString(sys.argv[1])
for setup in sys.argv[2:]:
    if not osim.InverseKinematicsTool(setup).run():
        sys.exit(f"InverseKinematicsTool.run() returned False on {setup}")
"""
OPENSIM_PROBE = "import opensim as osim; print(osim.GetVersionAndDate())"


# --------------------------------------------------------------------------- processes


def gojax_command() -> list[str]:
    """The ``gojax`` console script of this interpreter's environment (else on PATH, else
    ``python -m gojax.cli``, which runs the same ``console_script``)."""
    beside = Path(sys.executable).parent / "gojax"
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which("gojax")
    return [found] if found else [sys.executable, "-m", "gojax.cli"]


def _tail(path: Path, n: int = 3000) -> str:
    return path.read_bytes()[-n:].decode(errors="replace")


def run_process(cmd, *, env: dict, cwd: Path, timeout: float) -> dict:
    """Run ``cmd`` to its exit and measure it: wall seconds from just before the start to the
    reaping, the child's CPU seconds and peak RSS (``os.wait4``), the other processes' CPU
    share meanwhile, the exit status, and the tails of its stdout and stderr (written to files,
    not pipes, so that a chatty child never blocks). Killed after ``timeout`` s (0: never)."""
    with tempfile.TemporaryDirectory(prefix="gojax-bench-process-") as logs:
        out_path, err_path = Path(logs) / "stdout", Path(logs) / "stderr"
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            meter = h.CpuMeter()
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env, cwd=cwd)
            killed = threading.Event()

            def kill():
                killed.set()
                proc.kill()

            timer = threading.Timer(timeout, kill) if timeout else None
            if timer:
                timer.start()
            try:
                _, status, usage = os.wait4(proc.pid, 0)
            except BaseException:  # Ctrl-C: leave no process behind
                proc.kill()
                proc.wait()
                raise
            seconds = time.perf_counter() - t0
            if timer:
                timer.cancel()
            proc.returncode = os.waitstatus_to_exitcode(status)
            other = meter.other_fraction()
        return {
            "seconds": seconds,
            "returncode": proc.returncode,
            "timed_out": killed.is_set(),
            "cpu_seconds": usage.ru_utime + usage.ru_stime,
            "peak_rss_mib": usage.ru_maxrss / 1024.0,
            "other_cpu_fraction": other,
            "stdout_tail": _tail(out_path, 1500),
            "stderr_tail": _tail(err_path),
        }


def probe_opensim(env: dict, cwd: Path) -> tuple[str | None, str | None]:
    """``(OpenSim's version, None)`` when a child ``python`` can import ``opensim``, else ``(None, why)``."""
    try:
        p = subprocess.run(
            [sys.executable, "-c", OPENSIM_PROBE], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
        )
    except subprocess.TimeoutExpired:
        return None, "`import opensim` did not return within 300 s"
    if p.returncode:
        last = (p.stderr.strip().splitlines() or [f"exit status {p.returncode}"])[-1]
        return None, last
    return p.stdout.strip(), None


# --------------------------------------------------------------------------- inputs and outputs


def trc_times(path: Path) -> list[float]:
    """The Time column of a TRC file (s)."""
    lines = path.read_text().splitlines()
    times = []
    for line in lines[5:]:  # 3 header lines, the names, the X/Y/Z line, then data
        cells = line.split("\t")
        if len(cells) > 1 and cells[0].strip():
            times.append(float(cells[1]))
    return times


def opensim_setup(data: Path, results: Path, trial: Path, time_range, path: Path) -> Path:
    """``path``: a copy of Setup_IK.xml for ``trial`` with absolute paths, its outputs in the
    folder ``results`` and, if given, ``time_range`` (s)."""
    results.mkdir(parents=True, exist_ok=True)
    tree = ET.parse(setup_copy(data, results))
    (results / "setup_ik.xml").unlink()  # the results folder is emptied before every run
    tool = tree.getroot().find("InverseKinematicsTool")
    tool.find("marker_file").text = str(trial.resolve())
    if time_range is not None:
        tool.find("time_range").text = f"{time_range[0]:.6f} {time_range[1]:.6f}"
    path.parent.mkdir(parents=True, exist_ok=True)
    tree.write(path)
    return path


def opensim_outcome(folders) -> dict:
    """Frames written by the IK tool: the rows of each folder's ``ik.mot``."""
    frames, files = 0, 0
    for f in folders:
        mot = Path(f) / "ik.mot"
        if not mot.exists():
            continue
        files += 1
        lines = mot.read_text().splitlines()
        k = next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)
        if k is not None:
            frames += sum(1 for line in lines[k + 2 :] if line.strip())
    return {"results": files, "frames": frames}


def gojax_outcome(out: Path) -> dict:
    """Trial-model results written by ``gojax solve`` (its ``summary.json`` files) and their frames."""
    res = {"results": 0, "frames": 0, "converged": 0, "not_converged": 0, "implausible": 0}
    for f in sorted(out.rglob("summary.json")):
        s = json.loads(f.read_text())
        res["results"] += 1
        res["frames"] += int(s.get("frames") or 0)
        res["converged"] += int(s.get("converged_frames") or 0)
        res["not_converged"] += int(s.get("frames_not_converged") or 0)
        res["implausible"] += int(s.get("implausible_frames") or 0)
    return res


def cache_files(folder: Path) -> set:
    """The names of the files in a compilation cache folder."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()} if folder.is_dir() else set()


# --------------------------------------------------------------------------- cases


class Case:
    """One timed process, run ``repeats`` times: its command, environment and how to read its outputs."""

    def __init__(self, name, tool, cmd, *, env, cache, out_dirs, expected, models, n_models, trials, workdir):
        self.name, self.tool, self.cmd, self.env, self.cache = name, tool, cmd, env, cache
        self.out_dirs, self.expected, self.workdir = out_dirs, expected, workdir
        self.models, self.n_models, self.trials = models, n_models, trials
        self.runs: list[dict] = []
        self.warmup: dict | None = None

    def once(self, args, cache_dir: Path | None) -> dict:
        for d in self.out_dirs:  # every run writes into empty folders
            shutil.rmtree(d, ignore_errors=True)
            if self.tool == "opensim":
                d.mkdir(parents=True)
        env = dict(self.env)
        before = None
        if cache_dir is not None:
            env["GOJAX_CACHE_DIR"] = str(cache_dir)
            before = cache_files(cache_dir)
        r = run_process(self.cmd, env=env, cwd=self.workdir, timeout=args.timeout)
        if self.tool == "gojax":
            r["outcome"] = gojax_outcome(self.out_dirs[0])
            ok = r["returncode"] in (GOJAX_OK, GOJAX_PARTIAL) and not r["timed_out"]
        else:
            r["outcome"] = opensim_outcome(self.out_dirs)
            ok = r["returncode"] == 0 and not r["timed_out"]
        r["status"] = "timeout" if r["timed_out"] else ("ok" if ok else "failed")
        if ok and r["outcome"]["results"] < self.expected:
            r["status"] = "failed"
            r["why"] = f"{r['outcome']['results']} of {self.expected} results written"
        if cache_dir is not None:
            after = cache_files(cache_dir)
            r["cache_files_before"], r["cache_files_after"] = len(before), len(after)
            r["cache_files_new"] = sorted(after - before)[:20]
        if r["status"] == "ok":
            r["stdout_tail"] = r["stdout_tail"][-300:]
            r["stderr_tail"] = r["stderr_tail"][-1500:]
        return r

    def summary(self) -> dict:
        good = [r for r in self.runs if r["status"] == "ok"]
        s = [r["seconds"] for r in good]
        return {
            "name": self.name,
            "tool": self.tool,
            "cache": self.cache,
            "command": self.cmd,
            "models": self.models,
            "n_models": self.n_models,
            "trials": self.trials,
            "runs": self.runs,
            "warmup": self.warmup,
            "timed_runs": len(good),
            "failed_runs": len(self.runs) - len(good),
            "median_s": statistics.median(s) if s else None,
            "min_s": min(s) if s else None,
            "max_s": max(s) if s else None,
            "median_cpu_s": statistics.median(r["cpu_seconds"] for r in good) if good else None,
            "max_peak_rss_mib": max(r["peak_rss_mib"] for r in good) if good else None,
            "returncodes": [r["returncode"] for r in self.runs],
            "frames": good[0]["outcome"]["frames"] if good else None,
            "results": good[0]["outcome"]["results"] if good else None,
            "max_other_cpu_fraction": max((r["other_cpu_fraction"] or 0.0) for r in self.runs) if self.runs else None,
        }


def _announce(case: Case, r: dict, label: str = "") -> None:
    what = f"{r['seconds']:.2f} s" if r["status"] == "ok" else f"{r['status'].upper()} after {r['seconds']:.1f} s"
    print(f"  {case.name}{label}: {what} (exit {r['returncode']}, CPU {r['cpu_seconds']:.1f} s)", flush=True)
    if r["status"] != "ok":
        last = (r["stderr_tail"].strip().splitlines() or [""])[-1]
        print(f"    {(r.get('why') or last)[:300]}", flush=True)


def build_cases(args, data: Path, work: Path, env: dict, opensim: bool) -> dict:
    """The single-trial and session processes (OpenSim ones only if ``opensim``)."""
    gojax = gojax_command()
    static, walk = (data / STATIC).resolve(), (data / WALK).resolve()
    times = trc_times(walk)
    whole = (times[0] - TIME_TOL, times[-1] + TIME_TOL) if args.opensim_frames == "trial" else None
    extra = ["--quiet"] + (["--no-plot"] if args.no_plot else [])
    session = work / "session"
    session.mkdir()
    trials = []
    for k in range(args.session_trials):
        t = session / f"t{k + 1:02d}.trc"
        shutil.copyfile(walk, t)
        trials.append(t)
    cases = {}

    def gojax_case(name, files, model, cache, n_models, n_trials, flags=()):
        out = work / "out" / name.replace(" ", "_").replace(",", "_")
        cmd = [*gojax, "solve", str(static), *map(str, files), "--model", model, "--out", str(out), *extra, *flags]
        return Case(
            name,
            "gojax",
            cmd,
            env=env,
            cache=cache,
            out_dirs=[out],
            expected=n_models * n_trials,
            models=model,
            n_models=n_models,
            trials=n_trials,
            workdir=work,
        )

    for m in args.models:
        for cache in ("warm", "cold"):
            if cache == "cold" and args.no_cold:
                continue
            cases[f"gojax {m} {cache}"] = gojax_case(f"gojax {m} {cache}", [walk], m, cache, 1, 1)
    if args.session_trials:
        n = len(session_models(args))
        cases["gojax session warm"] = gojax_case(
            "gojax session warm", trials, args.session_models, "warm", n, len(trials)
        )
        if not args.no_plot:  # the outputs OpenSim writes too (motions, no figures)
            cases[SESSION_NO_PLOT] = gojax_case(
                SESSION_NO_PLOT, trials, args.session_models, "warm", n, len(trials), ["--no-plot"]
            )
    if opensim:
        for name, files in (("opensim", [walk]), ("opensim session", trials if args.session_trials else [])):
            if not files:
                continue
            folders = [work / "osim" / name.replace(" ", "_") / f"{k:02d}" for k in range(len(files))]
            where = work / "osim" / "setups"
            setups = [
                opensim_setup(data, d, f, whole, where / f"{name.replace(' ', '_')}_{k:02d}.xml")
                for k, (d, f) in enumerate(zip(folders, files))
            ]
            cmd = [sys.executable, "-c", OPENSIM_CHILD, args.opensim_log, *map(str, setups)]
            cases[name] = Case(
                name,
                "opensim",
                cmd,
                env=env,
                cache=None,
                out_dirs=folders,
                expected=len(files),
                models="gait2354 (subject01_simbody.osim)",
                n_models=1,
                trials=len(files),
                workdir=work,
            )
    return cases


def session_models(args) -> list[str]:
    import gojax as gj

    if args.session_models.strip().lower() == "all":
        return list(gj.JOINT_MODELS)
    return [m.strip().upper() for m in args.session_models.split(",") if m.strip()]


def measure(args, cases: dict, work: Path) -> None:
    """Cold runs (a fresh cache each), then the warm-ups, then the warm runs interleaved."""
    cold = [c for c in cases.values() if c.cache == "cold"]
    warm = [c for c in cases.values() if c.cache != "cold"]
    for k in range(args.repeats):
        for c in cold:
            folder = work / "cold-cache" / f"{c.name.replace(' ', '_')}-{k}"
            r = c.once(args, folder)
            r["cache_files_written"] = r["cache_files_after"]
            c.runs.append(r)
            _announce(c, r, f" (run {k + 1})")
            shutil.rmtree(folder, ignore_errors=True)
    warm_cache = work / "warm-cache"
    for c in warm:
        r = c.once(args, warm_cache if c.tool == "gojax" else None)
        c.warmup = r
        _announce(c, r, " (warm-up, untimed)")
    for k in range(args.repeats):
        for c in warm:
            r = c.once(args, warm_cache if c.tool == "gojax" else None)
            c.runs.append(r)
            _announce(c, r, f" (run {k + 1})")


# --------------------------------------------------------------------------- figures and checks


def acceptance(rows: dict, args) -> list[dict]:
    """The issue's figures: measured, target, met (None when a side is missing)."""
    med = {n: r["median_s"] for n, r in rows.items()}
    osim, out = med.get("opensim"), []
    for m in args.models:
        g = med.get(f"gojax {m} warm")
        ratio = g / osim if g is not None and osim else None
        out.append(
            {
                "figure": f"warm, one trial: gojax {m} ÷ OpenSim IK process",
                "measured": ratio,
                "unit": "x",
                "target": f"<= {TARGET_WARM_RATIO:g}",
                "met": None if ratio is None else ratio <= TARGET_WARM_RATIO,
            }
        )
    for m in args.models:
        g = med.get(f"gojax {m} cold")
        target = TARGET_COLD_S.get(m)
        if f"gojax {m} cold" not in rows:
            continue
        out.append(
            {
                "figure": f"cold cache, one trial: gojax {m}",
                "measured": g,
                "unit": "s",
                "target": "–" if target is None else f"<= {target:g} s",
                "met": None if g is None or target is None else g <= target,
            }
        )
    for name, what in (("gojax session warm", ""), (SESSION_NO_PLOT, ", --no-plot")):
        if name not in rows:
            continue
        g, o = med.get(name), med.get("opensim session")
        n_models = len(session_models(args))
        ratio = g / o if g is not None and o else None
        out.append(
            {
                "figure": f"warm session{what}, {args.session_trials} trials × {n_models} models: gojax ÷ OpenSim (1 model)",
                "measured": ratio,
                "unit": "x",
                "target": "< 1",
                "met": None if ratio is None else ratio < 1,
            }
        )
    return out


def checks(rows: dict, digests) -> list[str]:
    out = []
    for n, r in rows.items():
        runs = ([("warm-up", r["warmup"])] if r["warmup"] else []) + [
            (f"run {k + 1}", x) for k, x in enumerate(r["runs"])
        ]
        for label, x in runs:
            if x["status"] == "timeout":
                out.append(f"{n}, {label}: killed after {x['seconds']:.0f} s (--timeout); not timed")
            elif x["status"] == "failed":
                why = x.get("why") or (x["stderr_tail"].strip().splitlines() or [""])[-1][:200]
                out.append(f"{n}, {label}: exit status {x['returncode']} ({why}); not timed")
            elif r["tool"] == "gojax" and x["returncode"] == GOJAX_PARTIAL:
                o = x["outcome"]
                out.append(
                    f"{n}, {label}: exit status 3 (partial: {o['not_converged']} frame(s) not converged, "
                    f"{o['implausible']} implausible, of {o['frames']}); timed"
                )
            new = x.get("cache_files_new") or []
            if r["cache"] == "warm" and label != "warm-up" and new:
                out.append(
                    f"{n}, {label}: the warm cache gained {len(new)} file(s) ({', '.join(new[:3])}"
                    f"{', ...' if len(new) > 3 else ''}): something was compiled (did gojax's sources change?); "
                    "that run is not warm"
                )
    out += h.busy_check(
        [(f"{n} run {k + 1}", x["other_cpu_fraction"]) for n, r in rows.items() for k, x in enumerate(r["runs"])]
    )
    if len(set(digests)) > 1:
        out.append(f"gojax's sources changed during the benchmark ({' → '.join(digests)}): the runs are not comparable")
    return out


# --------------------------------------------------------------------------- report

COLUMNS = [
    "process",
    "trials × models",
    "cache",
    "runs",
    "median s",
    "min s",
    "max s",
    "CPU s",
    "peak RSS MiB",
    "frames",
    "exit statuses",
    "max other CPU %",
]


def _cells(r) -> list:
    f = h.fmt
    return [
        r["name"],
        f"{r['trials']} × {r['n_models']}",
        r["cache"] or "–",
        f"{r['timed_runs']}" + (f" ({r['failed_runs']} failed)" if r["failed_runs"] else ""),
        f(r["median_s"], ".2f"),
        f(r["min_s"], ".2f"),
        f(r["max_s"], ".2f"),
        f(r["median_cpu_s"], ".1f"),
        f(r["max_peak_rss_mib"], ".0f"),
        f(r["frames"], "d"),
        ", ".join(str(c) for c in r["returncodes"]),
        f(None if r["max_other_cpu_fraction"] is None else 100 * r["max_other_cpu_fraction"], ".0f"),
    ]


def markdown(res: dict) -> str:
    m, o = res["machine"], res["options"]
    rows = res["rows"]
    lines = [
        f"### Whole process: `gojax solve` against OpenSim's IK tool, subject01, {res['date'][:10]}",
        "",
        f"Wall seconds of whole processes, start to exit, median of {o['repeats']} run(s) each; OpenSim "
        f"{res['opensim_version'] or 'not run (' + str(res['opensim_absent']) + ')'}; OpenSim frames: "
        f"{'the whole trial' if o['opensim_frames'] == 'trial' else 'the setup time_range'}; gojax command "
        f"`{' '.join(Path(c).name if k == 0 else c for k, c in enumerate(res['gojax_command']))} solve ... --quiet"
        f"{' --no-plot' if o['no_plot'] else ''}`. {h.machine_line(m)}",
        "",
        *h.table(COLUMNS, [_cells(r) for r in rows.values()], "llll" + "r" * (len(COLUMNS) - 4)),
        "",
        "Acceptance (issue 15):",
        "",
        *h.table(
            ["figure", "measured", "target", "met"],
            [
                [
                    a["figure"],
                    h.fmt(a["measured"], ".2f") + (f" {a['unit']}" if a["measured"] is not None else ""),
                    a["target"],
                    "–" if a["met"] is None else ("yes" if a["met"] else "no"),
                ]
                for a in res["acceptance"]
            ],
            "lrrl",
        ),
        "",
        "Ratios are gojax seconds ÷ OpenSim seconds (> 1: gojax slower). cold: every run on a fresh empty "
        "`GOJAX_CACHE_DIR`; warm: on a folder filled by an untimed warm-up run of every command. CPU s: median "
        "user + system seconds of the process; peak RSS: the largest of its runs (`wait4`'s `ru_maxrss`).",
    ]
    lines += h.checks_lines(
        res["checks"],
        "Checks: every process exited 0 and wrote all its results, no warm run compiled anything, no timing was "
        "disturbed by other processes.",
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    p = h.parser(__doc__.split("\n\n")[0], repeats=3)
    add = p.add_argument
    add("--models", default="SSS,PPS", help="joint models of the one-trial runs, comma-separated (SSS,PPS)")
    add("--session-trials", type=int, default=10, help="copies of the walk in the session (10; 0: no session)")
    add("--session-models", default="all", help="--model of the session's gojax command (all: the seven)")
    add("--no-cold", action="store_true", help="skip the cold-cache runs")
    add("--no-opensim", action="store_true", help="gojax only")
    add(
        "--opensim-frames",
        default="trial",
        choices=("trial", "setup"),
        help="frames OpenSim solves: the whole trial, as gojax (default), or Setup_IK.xml's time_range",
    )
    add("--opensim-log", default="error", help="OpenSim's log level in its process (error; info: a line per frame)")
    add("--no-plot", action="store_true", help="pass --no-plot to gojax solve (default: it draws angles.png)")
    add("--timeout", type=float, default=900.0, help="seconds before a process is killed (900; 0: never)")
    add("--data", default=str(DATA), help="folder of subject01's files (../shared/data/opensim_gait2354_subject01)")
    add("--keep", action="store_true", help="keep the temporary folder (outputs, caches) and print its path")
    args = h.parse(p, argv, QUICK)
    env = dict(os.environ)  # the children's environment, before configure() adds to XLA_FLAGS
    env.pop("GOJAX_CACHE_DIR", None)
    import gojax as gj

    gj.configure(x64=True)  # the parent computes nothing; the machine record then shows gojax solve's settings
    args.models = [m.strip().upper() for m in args.models.split(",") if m.strip()]
    for m in args.models + session_models(args):
        gj.parse_joint_model(m)
    if args.repeats < 1:
        p.error("--repeats must be at least 1")

    data = Path(args.data)
    if h.missing_shared_data("bench_process", data, (STATIC, WALK, MODEL, SETUP)):
        return 0
    run = h.Run("process", args)
    work = Path(tempfile.mkdtemp(prefix="gojax-bench-process-"))
    digests = [h.source_digest()]
    try:
        version, why = (None, "--no-opensim") if args.no_opensim else probe_opensim(env, work)
        if version is None and not args.no_opensim:
            print(
                f"bench_process: OpenSim cannot be imported ({why}): timing gojax only; install it with "
                '`pip install ".[opensim]"` (PyPI wheels for CPython 3.11-3.13 on Linux x86_64)',
                flush=True,
            )
        elif version:
            print(f"OpenSim {version}", flush=True)
        cases = build_cases(args, data, work, env, opensim=version is not None)
        print(f"gojax: {' '.join(gojax_command())}; work folder {work}", flush=True)
        measure(args, cases, work)
        digests.append(h.source_digest())
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    rows = {n: c.summary() for n, c in cases.items()}
    res = {
        "data": str(data),
        "opensim_version": version,
        "opensim_absent": why,
        "gojax_command": gojax_command(),
        "walk_frames": len(trc_times(data / WALK)),
        "session_models": session_models(args),
        "gojax_source": digests,
        "rows": rows,
        "acceptance": acceptance(rows, args),
        "checks": checks(rows, digests),
    }
    run.finish(res, markdown, opensim=version)
    return 0


if __name__ == "__main__":
    sys.exit(main())
