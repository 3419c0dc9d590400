"""Settings of :func:`gojax.solve`: a :class:`Solver` with one settings object per method.

In the manner of optimistix, a method is an object whose fields are its strategy
(tolerances, step limits, how frames are batched); the :class:`Solver` says which method
runs first, which ones re-solve the frames it did not converge on, whether a parallel
mechanism starts from a spherical-joint solution and how trials are padded to share
compiled programs. Every field is static: changing one compiles a new program.
"""

from __future__ import annotations

import equinox as eqx

from .._errors import InputError

__all__ = ["Solver", "RigidSQP", "KKTNewton", "AugmentedLagrangian", "Padding", "BATCHINGS", "COMPILATIONS"]

#: How the per-frame methods (KKT-Newton, augmented Lagrangian) go over the frames.
BATCHINGS = ("vmap", "map", "scan")


def _check_batching(b):
    if b not in BATCHINGS:
        raise InputError(f"unknown batching {b!r}; choose one of {BATCHINGS}")


class RigidSQP(eqx.Module):
    """Sequential quadratic programming on the rigid-segment manifold: Gauss-Newton steps
    (and, with ``newton_below``, Newton's near the solution).

    Each segment moves rigidly (a rotation about its marker centroid and a translation),
    so only the joint constraints enter the linear algebra; the frames step in lock-step (in
    blocks of ``chunk_frames``) with a block-structured, frame-vectorised Cholesky solve, the loop run by
    :func:`optimistix.root_find`. With ``newton_below > 0``, once a frame's step is below it,
    its steps take the Lagrangian's curvature (markers, rotations and the joint constraints'
    constant Hessians, with the last multipliers) and converge quadratically. The fastest method.

    Attributes:
        step_tol: a frame stops when its last step moved no segment by more than this
            (metres and radians); it converged if then ``max |Phi| <= constraint_tol``.
        max_steps: iterations.
        max_step: the longest step: a segment rotates by at most this (rad) and moves by
            at most this (m) per iteration.
        newton_below: a frame whose last step was shorter than this (rad, m) takes Newton's
            step (0, the default: Gauss-Newton only; ``inf``: Newton's from the first step,
            as the default :attr:`Solver.fallback` does; a model whose joints do not join its
            segments into a tree always takes Gauss-Newton's). A Newton step that fails is
            followed by a Gauss-Newton one. On a CPU a Newton step costs two to three
            Gauss-Newton ones (the curvature, and the system eliminated segment by segment),
            and every frame of a call takes it: worth it where Gauss-Newton converges slowly.
        chunk_frames: frames are solved in blocks of this many (``lax.map``), each block
            iterating until its own frames are done, so that a converged frame waits only for
            the slowest frame of its block and padding frames cost nothing; None: all frames in
            one block. "auto" (the default): 32 on a CPU (measured on the shared real trials:
            10-40 % faster than one block of 256 frames on the short ones, the same on the
            synthetic 1000 frames; 16 and 48 no faster), one block on other devices, whose
            wide vector units want many frames at a time.
    """

    step_tol: float = eqx.field(static=True, default=1e-7)
    max_steps: int = eqx.field(static=True, default=30)
    max_step: float = eqx.field(static=True, default=0.05)
    newton_below: float = eqx.field(static=True, default=0.0)
    chunk_frames: int | str | None = eqx.field(static=True, default="auto")

    def __check_init__(self):
        c = self.chunk_frames
        if not (c is None or c == "auto" or (isinstance(c, int) and not isinstance(c, bool) and c >= 1)):
            raise InputError(f'RigidSQP.chunk_frames must be a positive number of frames, None or "auto", got {c!r}')


class KKTNewton(eqx.Module):
    """Newton's method on each frame's KKT conditions ``[grad f + K^T lambda; Phi] = 0``
    (Dumas's scheme), by :func:`optimistix.root_find` with :class:`optimistix.Newton`.

    Attributes:
        stationarity_tol: absolute tolerance of the KKT residual.
        max_steps: Newton steps.
        batching: "vmap" (frames in lock-step), "map" (``lax.map``, ``map_batch_size`` at a
            time) or "scan" (each frame warm-started from the previous solution).
        map_batch_size: frames per chunk with ``batching="map"`` (None: one at a time).
    """

    stationarity_tol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=50)
    batching: str = eqx.field(static=True, default="map")
    map_batch_size: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _check_batching(self.batching)


class AugmentedLagrangian(eqx.Module):
    """Augmented Lagrangian on each frame: multiplier updates ``lambda <- lambda + mu Phi``
    (``mu`` growing) around :func:`optimistix.least_squares` with
    :class:`optimistix.GaussNewton`. Survives redundant constraints (a singular KKT matrix).

    Attributes:
        outer_steps: multiplier updates; inner_steps: Gauss-Newton steps per subproblem.
        penalty, penalty_growth, penalty_max: the penalty ``mu`` schedule.
        rtol, atol: Gauss-Newton tolerances of each subproblem (optimistix's Cauchy criterion).
        batching, map_batch_size: as for :class:`KKTNewton`.
    """

    outer_steps: int = eqx.field(static=True, default=30)
    inner_steps: int = eqx.field(static=True, default=50)
    penalty: float = eqx.field(static=True, default=1e6)
    penalty_growth: float = eqx.field(static=True, default=10.0)
    penalty_max: float = eqx.field(static=True, default=1e10)
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-12)
    batching: str = eqx.field(static=True, default="map")
    map_batch_size: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _check_batching(self.batching)


def check_workers(workers) -> None:
    """Raise :class:`InputError` unless ``workers`` is a value of :attr:`Padding.workers`."""
    w = workers
    if not (w == "auto" or (isinstance(w, int) and not isinstance(w, bool) and w >= 1)):
        raise InputError(f'Padding.workers must be a positive number of calls or "auto", got {w!r}')


class Padding(eqx.Module):
    """How :func:`gojax.solve` lays a trial out so that trials share compiled programs.

    Attributes:
        frames: solve the trial in calls of ``chunk_frames`` frames of one compiled program,
            each padded with frames of missing markers (reported nowhere: they are cut off
            again), so that every trial length shares the program of its joint model (and the
            persistent compilation cache serves every trial). False: the whole trial in one
            call, unpadded (a program per trial length).
        chunk_frames: frames per call (times the number of devices). Within a call the rigid SQP's frames
            step in lock-step in blocks (:attr:`RigidSQP.chunk_frames`), and padding frames take
            no step.
        marker_slots: pad every segment's markers to this many slots (a multiple of 4 at
            least as large as the largest segment's count; 0: no marker padding), so that
            models of different marker sets share one program per joint model.
        workers: how many calls of the rigid SQP (:class:`RigidSQP` as the method) run side by
            side, on as many threads (``frames=True``, one device): a trial's frames are spread
            over at least this many calls where they make that many of its blocks
            (:func:`gojax.solver.frame_rows`). "auto" (the default): one per core this process
            may run on, at most 8, on a CPU; one on an accelerator. The solution is the same
            whatever the number (each frame is solved on its own); it is not part of a compiled
            program. A per-frame method's calls run one after the other (:mod:`gojax.solver._side_by_side`).
    """

    frames: bool = eqx.field(static=True, default=True)
    chunk_frames: int = eqx.field(static=True, default=256)
    marker_slots: int = eqx.field(static=True, default=8)
    workers: int | str = eqx.field(static=True, default="auto")

    def __check_init__(self):
        if int(self.chunk_frames) < 1:
            raise InputError(f"Padding.chunk_frames must be a positive number of frames, got {self.chunk_frames!r}")
        check_workers(self.workers)


#: The values of :attr:`Solver.compilation`.
COMPILATIONS = ("tiered", "optimised", "quick")


class Solver(eqx.Module):
    """How :func:`gojax.solve` solves: the one settings object of every solve.

    Attributes:
        method: the method run on every frame (default :class:`RigidSQP`).
        fallback: methods that re-solve, in turn, the frames that the previous ones did not
            converge on (``()``: none). The default: the rigid SQP with Newton's steps from the
            first (``newton_below=inf``), then KKT-Newton, then the augmented Lagrangian. The
            frames the main method leaves are those where Gauss-Newton converges slowly (large
            multipliers: the constraints' curvature it leaves out); Newton's steps from a
            converged neighbour take them in a few steps, all at once (Codamotion's trial with
            PSS: 234 frames in 20-36 ms, where KKT-Newton, one frame at a time, took 271 ms).
            Outside ``jax.jit`` each is a program of its own, compiled and run only when some
            frame reaches it, and starts each frame from the solution of the nearest converged
            frame of its trial (again, in rounds, as nearer frames converge).
        constraint_tol: a frame converged when ``max |Phi| <=`` this (mixed units: m, m^2,
            unitless; see ``Model.constraint_names``).
        staged: "auto" (default): for a model with a parallel mechanism (P), every frame
            first takes a few steps of the same model with spherical knee and ankle
            (:attr:`spherical_start`), which bring the segments together about shared
            joint centres, and the final solve starts there, so that no frame lands on a
            wrong assembly branch; "always" or "never". Skipped for the frames that
            ``q_init`` starts.
        spherical_start: the :class:`RigidSQP` settings of that first stage: a start, not
            an answer, so a few loose steps from the same marker-based guess (inside
            ``jax.jit``, in the final solve's program; outside it, on one device, in a
            program of its own, compiled beside the final solve's).
        padding: :class:`Padding` of the trial (outside ``jax.jit`` only).
        compilation: how the programs of a call outside ``jax.jit`` are compiled (the same
            solutions: ``q`` to rounding where the step counts agree; :mod:`gojax._tiers`):
            "tiered" (default): quickly (XLA's
            CPU backend without LLVM's optimisations: about 40 % less compile time, each solve
            5-6x slower) while a program has solved fewer than ``gojax.solver.TIER_FRAMES``
            frames in all (counted over processes with the persistent cache on), then
            optimised, or optimised at once where an optimised program is ready (compiled
            in this process, stored by an earlier one, or by :func:`gojax.warm_up`); the
            fallback methods' programs optimised at once (their quick builds save little);
            "optimised": always optimised (what a timing after compilation wants); "quick":
            always quick.
    """

    method: RigidSQP | KKTNewton | AugmentedLagrangian = RigidSQP()
    fallback: tuple[RigidSQP | KKTNewton | AugmentedLagrangian, ...] = (
        RigidSQP(max_steps=20, max_step=0.1, newton_below=float("inf")),
        KKTNewton(),
        AugmentedLagrangian(),
    )
    constraint_tol: float = eqx.field(static=True, default=1e-10)
    staged: str = eqx.field(static=True, default="auto")
    spherical_start: RigidSQP = RigidSQP(step_tol=1e-4, max_steps=5)
    padding: Padding = Padding()
    compilation: str = eqx.field(static=True, default="tiered")

    def __check_init__(self):
        if self.compilation not in COMPILATIONS:
            raise InputError(
                f"Solver.compilation must be one of {', '.join(map(repr, COMPILATIONS))}, got {self.compilation!r}"
            )
        if not isinstance(self.method, (RigidSQP, KKTNewton, AugmentedLagrangian)):
            raise InputError(
                f"Solver.method must be gj.RigidSQP(), gj.KKTNewton() or gj.AugmentedLagrangian(), got {self.method!r}"
            )
        for f in self.fallback:
            if not isinstance(f, (RigidSQP, KKTNewton, AugmentedLagrangian)):
                raise InputError(
                    f"Solver.fallback holds methods (gj.RigidSQP(), gj.KKTNewton(), gj.AugmentedLagrangian()), got {f!r}"
                )
        if not isinstance(self.spherical_start, RigidSQP):
            raise InputError(f"Solver.spherical_start must be a gj.RigidSQP(), got {self.spherical_start!r}")
        if self.staged not in ("auto", "always", "never"):
            raise InputError(f"Solver.staged must be 'auto', 'always' or 'never', got {self.staged!r}")
