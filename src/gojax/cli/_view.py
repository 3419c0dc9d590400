"""``gojax view OUT_DIR [OTHER_OUT_DIR]``: the interactive 3-D page of a ``gojax solve`` result.

Reads the ``scene.npz`` that ``gojax solve`` writes in each result folder (one trial and model) and
writes one self-contained HTML file (opens offline, from disk). Two folders: the two results side by
side, or in one view with ``--overlay`` (two models of the same trial).
"""

from __future__ import annotations

from pathlib import Path

from .._errors import CommandLineError

__all__ = ["view"]


def _scene_folder(folder: Path) -> Path:
    """``folder`` itself when it holds a scene; else a clear error naming the folders below that do."""
    from ..view import SCENE_FILE

    if not folder.exists():
        raise CommandLineError(f"no such folder: {folder}")
    if folder.is_file() and folder.suffix == ".npz":
        return folder
    if (folder / SCENE_FILE).is_file():
        return folder
    below = sorted(p.parent for p in folder.glob(f"*/**/{SCENE_FILE}"))
    if below:
        shown = ", ".join(str(p) for p in below[:6]) + (" ..." if len(below) > 6 else "")
        raise CommandLineError(
            f"{folder} holds the results of {len(below)} trial(s) or model(s): give one of them ({shown}), "
            "or two to compare them"
        )
    raise CommandLineError(
        f"no {SCENE_FILE} in {folder}: give a result folder of `gojax solve` (a solve of this version writes "
        "one per trial and model; solve again to get one)"
    )


def view(args) -> int:
    from ..view import read_scene, write_page

    folders = [_scene_folder(Path(d)) for d in args.out_dirs]
    if len(folders) > 2:
        raise CommandLineError(f"gojax view shows one or two results, got {len(folders)} folders")
    if args.overlay and len(folders) != 2:
        raise CommandLineError("--overlay needs two result folders (two models of the same trial)")
    scenes = [read_scene(f) for f in folders]
    out = Path(args.output) if args.output else (folders[0] if folders[0].is_dir() else folders[0].parent) / "view.html"
    try:
        path = write_page(out, scenes, overlay=args.overlay)
    except OSError as e:
        raise CommandLineError(f"cannot write {out}: {e.strerror or e}; choose another file with -o") from None
    size = path.stat().st_size / 1e6
    how = "" if len(scenes) == 1 else (" overlaid" if args.overlay else " side by side")
    print(
        f"gojax view: {', '.join(s.meta['title'] for s in scenes)}{how}, {scenes[0].n_frames} frames -> "
        f"{path} ({size:.1f} MB; open it in a web browser, no server needed)"
    )
    return 0
