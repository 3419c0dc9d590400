"""Compiled programs: the guard against the kernel's memory-map limit
(gojax.solver.release_compiled_if_needed), the program cache and its warm-up (``gojax warmup``)."""

import json
import os
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import gojax as gj
from gojax.solver import memory_maps, release_compiled_if_needed


def test_release_unmaps_compiled_programs_and_solving_goes_on():
    if memory_maps() is None:
        pytest.skip("/proc/self/maps not available (not Linux)")
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
    release_compiled_if_needed(1e-9)  # JAX's compiled programs and gojax's (kept compiled) dropped
    unheld = memory_maps()[0]
    before = gj.solve(model, trial)
    jax.block_until_ready(before.q)
    held = memory_maps()[0]
    assert held > unheld + 100  # the solver's programs map hundreds of regions
    assert release_compiled_if_needed(1.0) is False  # far below the limit: nothing dropped
    assert release_compiled_if_needed(1e-9) is True
    assert memory_maps()[0] < held - 0.5 * (held - unheld)  # most of the solver's mappings are gone
    again = gj.solve(model, trial)  # compiles again
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(before.q))


_SOLVE = """
import sys, numpy as np, gojax as gj
gj.configure(cache=sys.argv[1])
model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
sol = gj.solve(model, trial)
np.save(sys.argv[2], np.asarray(sol.q))
print("compile_seconds", sol.timing.compile_seconds)
print("imported", sorted(m for m in ("optimistix", "scipy") if m in sys.modules))
"""


def _solve_in_fresh_process(cache, out):
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-c", _SOLVE, str(cache), str(out)], capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return np.load(out), run.stderr, run.stdout


def test_program_cache_serves_later_processes_and_replaces_bad_entries(tmp_path):
    """The solve program is stored in ``gojax-programs`` and loaded by the next process (the same q
    to the last bit, no new entry); an entry stored by a process whose compilation JAX's own cache
    served works as well (serialised executables did not: some of their functions went missing);
    a damaged entry is reported, replaced, and the answer is unchanged."""
    cache = tmp_path / "cache"
    q1, _, _ = _solve_in_fresh_process(cache, tmp_path / "q1.npy")
    programs = sorted((cache / "gojax-programs").glob("*.bin"))
    assert len(programs) == 1
    q2, _, out2 = _solve_in_fresh_process(cache, tmp_path / "q2.npy")
    assert sorted((cache / "gojax-programs").glob("*.bin")) == programs  # loaded, not compiled again
    np.testing.assert_array_equal(q2, q1)
    # a process that loads the solver imports neither optimistix (nothing is traced) nor scipy
    # (the program has no LAPACK call, so JAX's LAPACK set-up is skipped): 0.6 s of a command
    assert "imported []" in out2, out2
    # JAX's cache holds the executable, gojax's does not: the new entry must be complete
    programs[0].unlink()
    q3, _, _ = _solve_in_fresh_process(cache, tmp_path / "q3.npy")
    q4, err4, _ = _solve_in_fresh_process(cache, tmp_path / "q4.npy")
    assert "gojax:" not in err4, err4[-2000:]
    np.testing.assert_array_equal(q3, q1)
    np.testing.assert_array_equal(q4, q1)
    # a damaged entry: warned about, replaced, same answer
    path = next((cache / "gojax-programs").glob("*.bin"))
    path.write_bytes(path.read_bytes()[:1000])
    q5, err5, _ = _solve_in_fresh_process(cache, tmp_path / "q5.npy")
    assert "could not be loaded" in err5, err5[-2000:]
    np.testing.assert_array_equal(q5, q1)
    assert path.stat().st_size > 1000  # stored again, whole


_WARM_THEN_SOLVE = """
import sys, numpy as np, gojax as gj
gj.configure(cache=sys.argv[1])
from gojax.study.synthetic import subject_model
if sys.argv[2] == "warm":
    print(gj.solver.warm_up(subject_model("SSS", "right")))
else:
    model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=40, noise_mm=2.0, sta_mm=10.0)
    solver = gj.Solver(method=gj.RigidSQP(max_steps=2)) if sys.argv[2] == "hard" else gj.Solver()
    sol = gj.solve(model, trial, solver)
    assert bool(np.all(sol.converged)), sol.report()
    print("fallback_frames", sol.timing.fallback_frames)
"""


def test_warm_up_compiles_the_programs_that_solve_then_loads(tmp_path):
    """``gojax warmup``'s function stores the main program of a joint model and one program per
    fallback method; a later process's ``gj.solve`` of another trial of that joint model finds them
    (no new entry), the fallback ones (LAPACK factorisations inside) included when frames need them."""
    import subprocess
    import sys

    cache = tmp_path / "cache"

    def run(mode):
        out = subprocess.run(
            [sys.executable, "-c", _WARM_THEN_SOLVE, str(cache), mode], capture_output=True, text=True, timeout=900
        )
        assert out.returncode == 0, out.stderr[-3000:]
        return out.stdout, sorted(p.name for p in (cache / "gojax-programs").glob("*.bin"))

    _, warmed = run("warm")
    assert len(warmed) == 1 + len(gj.Solver().fallback)  # the main program and one per fallback method
    _, after = run("plain")
    assert after == warmed  # the main program was the warmed one
    out, after_hard = run("hard")  # two steps only: most frames go to the fallback
    assert int(out.split("fallback_frames")[1]) > 0
    assert len(after_hard) == len(warmed) + 1 and set(warmed) <= set(after_hard)  # a new main program; the rest reused


_WARM_THEN_SOLVE_STAGED = """
import sys, json, numpy as np, gojax as gj
gj.configure(cache=sys.argv[1])
from gojax.study.synthetic import subject_model
if sys.argv[2] == "warm":
    print(gj.solver.warm_up(subject_model("PSS", "right"), fallback=False))
else:
    model, trial, _ = gj.synthetic.walking_trial(joints="PSS", n_frames=40, noise_mm=1.0, sta_mm=3.0)
    sol = gj.solve(model, trial)
    assert bool(np.all(sol.converged)) and sol.timing.staged and sol.timing.fallback_frames == 0, sol.report()
"""


def test_warm_up_of_a_staged_model_stores_the_two_programs_that_solve_runs(tmp_path):
    """A model with a parallel mechanism is solved by two programs (the spherical first stage,
    then the solve from it); ``gojax warmup``'s function stores both, under the labels that
    ``main_program_labels`` gives for preloading, and a later process's solve adds no program."""
    import subprocess

    cache = tmp_path / "cache"

    def run(mode):
        out = subprocess.run(
            [sys.executable, "-c", _WARM_THEN_SOLVE_STAGED, str(cache), mode],
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert out.returncode == 0, out.stderr[-3000:]
        return sorted(p.name for p in (cache / "gojax-programs").glob("*.bin"))

    warmed = run("warm")
    assert len(warmed) == 2 and sum(name.startswith("start-") for name in warmed) == 1, warmed
    labels = json.loads((cache / "gojax-programs" / "labels.json").read_text())
    assert set(gj.solver.main_program_labels([{"right": "PSS"}])) == set(labels), labels
    assert run("plain") == warmed


def test_warmup_command_refuses_what_it_cannot_do(tmp_path):
    """``gojax warmup`` with the cache off says so and exits 2; an unknown model names the valid ones."""
    import os
    import subprocess

    gojax = Path(sys.executable).with_name("gojax")
    off = subprocess.run(
        [str(gojax), "warmup", "--models", "SSS"],
        capture_output=True,
        text=True,
        env={**{k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}, "GOJAX_CACHE_DIR": ""},
    )
    assert off.returncode == 2 and "cache is off" in off.stderr
    env = {**os.environ, "GOJAX_CACHE_DIR": str(tmp_path / "c")}
    bad = subprocess.run([str(gojax), "warmup", "--models", "SSX"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "SSX" in bad.stderr and "PPS" in bad.stderr


_PRELOAD = """
import sys, threading, numpy as np, jax, gojax as gj
from gojax.solver import main_program_labels, preload_programs
gj.configure(cache=sys.argv[1])
events = []
jax.monitoring.register_event_duration_secs_listener(lambda name, d, fun_name="", **_: events.append((name, fun_name)))
SOLVER = ("jit(<lambda>)", "jit(call)")  # the solve program, traced (and lowered) or loaded
model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
labels = main_program_labels([model.joint_models])
mode = sys.argv[2]
if mode == "before":  # loaded ahead, then solved: nothing traced, the program's compilation not redone
    print("ready", preload_programs(labels + ["solve no such model"]))
    n = len(events)
    sol = gj.solve(model, trial)
    print("traced", sum(e == ("/jax/core/compile/jaxpr_trace_duration", "<lambda>") for e in events[n:]))
elif mode == "together":  # loaded by a second thread while this one solves: compiled once, by one of them
    t = threading.Thread(target=preload_programs, args=(labels,))
    t.start()
    sol = gj.solve(model, trial)
    t.join()
print("compiled", sum(e[0] == "/jax/core/compile/backend_compile_duration" and e[1] in SOLVER for e in events))
np.save(sys.argv[3], np.asarray(sol.q))
"""


def test_programs_loaded_ahead_are_the_programs_solve_runs(tmp_path):
    """``preload_programs`` makes ready, from the program cache, the program that a later
    ``gj.solve`` runs (found under its label): that solve traces nothing and gives the same q to
    the last bit; a label with no program is skipped; loaded in a second thread while the solve
    runs, the program is made once (the solve waits for it), not twice."""
    import subprocess

    cache = tmp_path / "cache"
    q_first, _, _ = _solve_in_fresh_process(cache, tmp_path / "q0.npy")  # stores the program, notes its label

    def run(mode):
        out = subprocess.run(
            [sys.executable, "-c", _PRELOAD, str(cache), mode, str(tmp_path / f"{mode}.npy")],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr[-3000:]
        return dict(line.split(" ", 1) for line in out.stdout.strip().splitlines()), np.load(tmp_path / f"{mode}.npy")

    said, q = run("before")
    assert "no such model" not in said["ready"] and said["ready"].count("solve ") == 1, said
    assert said["traced"] == "0", said
    np.testing.assert_array_equal(q, q_first)
    alone = int(said["compiled"])
    said, q = run("together")
    assert int(said["compiled"]) == alone, said  # the solve program's compilation (a cache read) once
    np.testing.assert_array_equal(q, q_first)


_LIBRARY_FUSIONS = """
import sys, numpy as np, jax, gojax as gj
from gojax import _cache
from gojax.solver import release_compiled_if_needed
model, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=6)
answers = []
for options in (_cache.COMPILER_OPTIONS, {}):
    release_compiled_if_needed(1e-9)  # gojax's kept programs dropped: the next solve compiles
    _cache.COMPILER_OPTIONS = options
    sol = gj.solve(model, trial)
    answers.append(np.asarray(sol.q))
    fused = any("ynn_fusion" in p.as_text() for p in _cache._PROGRAMS.values())
    print(bool(np.all(np.asarray(sol.converged))), fused)
np.save(sys.argv[1], np.stack(answers))
"""


def test_solver_programs_compile_without_library_fusions_to_the_same_answer(tmp_path):
    """The program cache compiles with ``COMPILER_OPTIONS``: no YNNPACK fusion in the compiled
    solver (1.5x quicker on the solver's small batched algebra, see ``gojax._cache``), and the
    same ``q`` as the program compiled with XLA's defaults, to rounding. In a process that
    :func:`gojax.configure` did not set up (as a library user's), whose XLA flags are XLA's own."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    run = subprocess.run(
        [sys.executable, "-c", _LIBRARY_FUSIONS, str(tmp_path / "q.npy")],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    (converged, fused), (converged_default, fused_default) = [line.split() for line in run.stdout.split("\n")[:2]]
    assert converged == converged_default == "True"
    assert fused == "False"
    mine, default = np.load(tmp_path / "q.npy")
    np.testing.assert_allclose(mine, default, rtol=0, atol=1e-12)
    if fused_default != "True":
        pytest.skip("this jaxlib makes no YNNPACK fusion in the solver by default: nothing to compare")


_CONFIGURED = """
import os, sys, jax, jax.numpy as jnp, gojax as gj
gj.configure(ynnpack_fusions=sys.argv[1] == "on")
x = jnp.ones((256, 4, 3, 3))
text = jax.jit(lambda a: jnp.sum(a * a[..., ::-1], axis=-1)).lower(x).compile().as_text()
print(os.environ.get("XLA_FLAGS", ""), "|", "ynn_fusion" in text)
"""


def test_configure_turns_ynnpack_fusions_off_unless_asked():
    """``gj.configure()`` adds the flag that turns XLA's YNNPACK fusions off (jaxlib 0.10.2 or newer),
    and the process compiles none in a batched small reduction, which YNNPACK takes by default;
    ``ynnpack_fusions=True`` leaves XLA's default."""
    import os
    import subprocess

    from gojax._config import _jaxlib_at_least

    if not _jaxlib_at_least(0, 10, 2):
        pytest.skip("jaxlib older than 0.10.2: gojax does not set the flag")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    seen = {}
    for ynnpack in ("off", "on"):
        run = subprocess.run(
            [sys.executable, "-c", _CONFIGURED, ynnpack], capture_output=True, text=True, timeout=300, env=env
        )
        assert run.returncode == 0, run.stderr[-2000:]
        flags, fused = run.stdout.strip().rsplit("|", 1)
        seen[ynnpack] = (flags, fused.strip() == "True")
    assert "--xla_cpu_experimental_ynn_fusion_type=" in seen["off"][0] and not seen["off"][1]
    assert "ynn_fusion_type" not in seen["on"][0]
    if not seen["on"][1]:
        pytest.skip("this jaxlib makes no YNNPACK fusion of the reduction by default: the flag changed nothing here")


@pytest.mark.parametrize(
    "installed, answer",
    [("0.10.2", True), ("0.10.10", True), ("0.11.0rc1", True), ("0.10.1", False), ("0.9.12", False), ("1.0", True)],
)
def test_jaxlib_versions_are_compared_by_number(monkeypatch, installed, answer):
    import importlib.metadata

    from gojax._config import _jaxlib_at_least

    monkeypatch.setattr(importlib.metadata, "version", lambda name: installed)
    assert _jaxlib_at_least(0, 10, 2) is answer


def test_exported_programs_are_loaded_one_thread_at_a_time(tmp_path, monkeypatch):
    """A preload in a second thread and the solve's own load never deserialise or lower exported
    programs at the same time; their XLA compilations may run side by side. With both loads
    at once (a preload of the program that another gojax version stored under the label, while
    the solve loads its own), ``gojax solve`` crashed with a segmentation fault in 3 of 3 tries
    (jaxlib 0.10.2); here the loading and the compilation are stand-ins that record how many
    threads are inside each."""
    import threading
    import time

    from gojax import _cache

    count = threading.Lock()
    inside = {"load": [0, 0], "compile": [0, 0]}  # [now, most]

    def stand_in(part, result, seconds):
        def run(*args, **kwargs):
            with count:
                inside[part][0] += 1
                inside[part][1] = max(inside[part][1], inside[part][0])
            time.sleep(seconds)
            with count:
                inside[part][0] -= 1
            return result

        return run

    monkeypatch.setattr(_cache, "program_folder", lambda: tmp_path)
    monkeypatch.setattr(_cache, "_PROGRAMS", {})
    monkeypatch.setattr(_cache, "_load", lambda path: ("an exported program", False))
    monkeypatch.setattr(_cache, "_lowered_exported", stand_in("load", "a lowered program", 0.2))
    monkeypatch.setattr(_cache, "_compile", stand_in("compile", lambda *xs: (), 0.5))
    (tmp_path / _cache.PROGRAM_INDEX).write_text(json.dumps({"another version's": ["solve", "0" * 64]}))
    preload = threading.Thread(target=_cache.preload_programs, args=(["another version's"],))
    own = threading.Thread(target=_cache.run_program, args=("solve", lambda s, d: (), None, (np.zeros(3),)))
    preload.start()
    time.sleep(0.05)  # the preload is inside when the solve's load begins
    own.start()
    preload.join()
    own.join()
    assert len(_cache._PROGRAMS) == 2  # both programs were made
    assert inside["load"][1] == 1
    assert inside["compile"][1] == 2  # the solve's load waited for the preload's, not for its compilation


def test_a_stored_program_is_marked_by_whether_it_calls_lapack(tmp_path, monkeypatch):
    """The mark that decides whether loading a program sets up JAX's LAPACK kernels: a program
    with a LAPACK factorisation (``jnp.linalg.solve``) is marked, one without is not (though the
    word can be in its source locations: this test's name), and the mark agrees with the custom
    calls of the module's text."""
    import jax.numpy as jnp

    from gojax import _cache

    monkeypatch.setattr(_cache, "program_folder", lambda: tmp_path)
    monkeypatch.setattr(_cache, "_PROGRAMS", {})
    a = np.eye(3) * 2.0 + 0.1
    b = np.arange(3.0)
    with jax.enable_x64(True):
        (x,) = _cache.run_program("with-lapack", lambda s, d: (jnp.linalg.solve(d[0], d[1]),), None, (a, b))
        (y,) = _cache.run_program("without", lambda s, d: (d[0] @ d[1],), None, (a, b))
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-12)
    np.testing.assert_allclose(y, a @ b, rtol=1e-12)
    for name, calls in (("with-lapack", True), ("without", False)):
        (entry,) = tmp_path.glob(f"{name}-*.bin")
        exported, lapack = _cache._load(entry)
        assert lapack is calls
        assert ("stablehlo.custom_call @lapack_" in exported.mlir_module()) is calls


def test_program_keys_are_the_digest_of_their_parts_found_again_by_the_parts(monkeypatch):
    """A program's key is worked out once per distinct parts and found again by them (compared
    as jit compares static arguments): equal parts built anew give the digest itself, and any
    part that determines the program (a setting, a static leaf's type, an input's shape or dtype,
    the XLA flags, the float64 switch) gives another key."""
    import equinox as eqx

    from gojax import _program_keys as K

    class Settings(eqx.Module):
        steps: int = eqx.field(static=True)
        tol: float = eqx.field(static=True)

    def key(settings, leaf=2, shape=(4, 3), dtype=np.float64):
        static = (settings, leaf)
        leaves, treedef = jax.tree_util.tree_flatten((jax.ShapeDtypeStruct(shape, dtype), np.zeros(2)))
        return K.program_key("solve", static, treedef, leaves)

    K._known_digest.cache_clear()
    first = key(Settings(30, 1e-7))
    assert K._known_digest.cache_info().currsize == 1
    assert key(Settings(30, 1e-7)) == first  # found by its parts: equal, built anew
    assert K._known_digest.cache_info().hits == 1 and K._known_digest.cache_info().currsize == 1
    with monkeypatch.context() as without_memo:  # the digest worked out again
        without_memo.setattr(K, "_known_digest", K._digest)
        assert key(Settings(30, 1e-7)) == first  # the memo holds the digest of the parts
    flags = os.environ.get("XLA_FLAGS", "")
    others = [
        key(Settings(31, 1e-7)),
        key(Settings(30, 1e-6)),
        key(Settings(30, 1e-7), leaf=2.0),  # 2 == 2.0, but another type
        key(Settings(30, 1e-7), shape=(5, 3)),
        key(Settings(30, 1e-7), dtype=np.float32),
        key(Settings(30, 1e-7), dtype=np.int32),
    ]
    with jax.enable_x64(not jax.config.jax_enable_x64):
        others.append(key(Settings(30, 1e-7), dtype=np.int32))  # an input JAX keeps as int32 either way
    monkeypatch.setenv("XLA_FLAGS", flags + " --xla_cpu_enable_fast_min_max=false")
    others.append(key(Settings(30, 1e-7)))
    assert len({first, *others}) == len(others) + 1


def test_a_staged_solve_takes_its_programs_in_memory_without_a_thread(monkeypatch):
    """Once the two programs of a staged model are in memory, a solve takes them at once: no
    thread is started to prepare them, and the solution is the same."""
    from gojax.solver import _programs

    _, trial, _ = gj.synthetic.walking_trial(joints="SSS", n_frames=12, noise_mm=1.0, sta_mm=3.0, seed=4)
    model = gj.synthetic.subject_model("PPS")  # the same markers; a PPS truth takes longer to make
    solver = gj.Solver(compilation="quick")  # the quick programs: the same look-up, less to compile
    first = gj.solve(model, trial, solver=solver)

    def no_thread(*args, **kwargs):
        raise AssertionError("a thread was started for programs already in memory")

    monkeypatch.setattr(_programs.threading, "Thread", no_thread)
    again = gj.solve(model, trial, solver=solver)
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(first.q))
    assert again.timing.compile_seconds == 0.0


def test_host_work_is_kept_per_model_object_and_never_shared_by_equal_looking_ones():
    """The host work kept between calls of ``gj.solve`` (:mod:`gojax._memo`) is found by the
    model and settings objects themselves: a second model of the same structure with other
    constants gets its own solution, the first model's solution comes back unchanged after it,
    and a copy of the second (equal, another object) gives the second's solution."""
    import equinox as eqx

    from gojax._memo import IdentityMemo

    calls = []
    memo = IdentityMemo(lambda a, b: calls.append((a, b)) or len(calls), size=2)
    x, y, x_again = [1.0], [2.0], [1.0]
    assert memo(x, y) == 1 and memo(x, y) == 1  # kept
    assert memo(x_again, y) == 2  # equal, but another object: computed
    assert memo(y, x) == 3 and memo(x, y) == 4  # (x, y) dropped: only the last 2 are kept

    _, trial, _ = gj.synthetic.walking_trial(joints="PPS", n_frames=12, noise_mm=1.0, sta_mm=3.0, seed=5)
    model = gj.synthetic.subject_model("PPS")
    other = eqx.tree_at(lambda m: m.marker_coords, model, model.marker_coords * 1.02)  # the markers moved
    solver = gj.Solver(compilation="quick")  # the quick programs: the same host work, less to compile
    first = np.asarray(gj.solve(model, trial, solver=solver).q)
    second = np.asarray(gj.solve(other, trial, solver=solver).q)
    assert np.nanmax(np.abs(second - first)) > 1e-4  # the other model's own answer
    np.testing.assert_array_equal(np.asarray(gj.solve(model, trial, solver=solver).q), first)
    copy = jax.tree_util.tree_map(lambda a: a.copy() if hasattr(a, "copy") else a, other)
    assert copy is not other
    np.testing.assert_array_equal(np.asarray(gj.solve(copy, trial, solver=gj.Solver(compilation="quick")).q), second)


@pytest.mark.parametrize("cores", [1, 2, 4])
def test_a_command_loads_its_programs_on_threads_each_once_in_the_order_it_needs_them(monkeypatch, cores):
    """`gojax solve` loads the programs of its models ahead (gojax.cli._solve._Preload) on up to
    PRELOAD_THREADS threads, one per core: every label once, taken in the order the solves need
    them (a thread takes the next label when its own is loaded), and stop() waits for them."""
    import threading
    import time
    from types import SimpleNamespace

    from gojax import solver
    from gojax.cli import _solve
    from gojax.solver import main_program_labels

    taken, threads, lock = [], set(), threading.Lock()

    def load(labels, quick):
        with lock:
            taken.extend(labels)
            threads.add(threading.current_thread().name + str(threading.get_ident()))
        time.sleep(0.02)  # a program's reading: the other thread takes the next label meanwhile
        return labels

    monkeypatch.setattr(solver, "preload_programs", load)
    monkeypatch.setattr(solver, "host_cores", lambda: cores)
    args = SimpleNamespace(model="all", side=None, trials=["a.trc", "b.trc"])
    expected = main_program_labels([{s: m for s in ("right", "left")} for m in _solve._model_names("all")])
    preload = _solve._Preload(args)
    for thread in preload._threads:
        thread.join(timeout=10)
    preload.stop()
    assert sorted(taken) == sorted(expected) and len(taken) == len(set(taken))  # each once
    assert [expected.index(x) for x in taken[:2]] in ([0, 1], [1, 0])  # the first ones first
    assert len(threads) == min(cores, _solve.PRELOAD_THREADS) == len(preload._threads)
