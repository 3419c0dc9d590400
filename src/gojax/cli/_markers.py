"""``gojax markers FILE``: how gojax reads a trial's labels, and an editable marker-set file."""

from __future__ import annotations

import sys
from pathlib import Path

from .._errors import CommandLineError, Error, MarkerSetError

__all__ = ["markers"]

_PROTOCOLS = {
    "medial": "medial and lateral epicondyles and malleoli: joint centres from the landmarks",
    "lateral-only": "lateral knee and ankle markers only (Plug-in Gait, CGM, Helen Hayes, Codamotion, Davis): "
    "knee and ankle centres from the lateral markers and the knee and ankle widths",
    "incomplete": "not a lower-limb protocol gojax can build a model from",
}


def _load(path: Path, units):
    from ..data import load_trial

    try:
        return load_trial(path, units=units), ""
    except Error as e:
        if units is not None or "units" not in str(e).lower():
            raise
        return load_trial(path, units="mm"), " (its length units are unknown; the labels do not need them)"


def _grouped(ignored: dict) -> list:
    by = {}
    for lab, why in ignored.items():
        by.setdefault(why, []).append(lab)
    return [f"  {', '.join(labs)}: {why}" for why, labs in by.items()]


def markers(args) -> int:
    from ..subject import detect_markerset, get_markerset, markerset_from_labels, missing_by_model, read_labels
    from ..subject._markersets import LATERAL_REQUIRED, REQUIRED, protocol_of, to_toml

    path = Path(args.file)
    if not path.exists():
        raise CommandLineError(f"no such file: {path}")
    trial, units_note = _load(path, args.units)
    lmap = read_labels(trial)
    print(
        f"{path.name}: {len(trial.labels)} labels{units_note}" + (f", subject {lmap.subject!r}" if lmap.subject else "")
    )
    for n in lmap.notes:
        print(f"  note: {n}")
    sides = ("right", "left") if args.side == "both" else (args.side,)
    chosen, failure, used = None, None, set()
    for side in sides:
        try:
            r = detect_markerset(trial, side, args.markerset, require_landmarks=False)
        except MarkerSetError as e:
            failure = str(e)
            print(f"{side} limb: no protocol recognised; roles read: " + (lmap.one_line() or "none"))
            continue
        chosen = chosen or r
        used |= set(r.roles)
        print(f"{side} limb: protocol {r.protocol} ({_PROTOCOLS[r.protocol]}); marker set {r.name!r}")
        print(f"  roles: {r.one_line()}")
        counts = {s: len(v) for s, v in r.segments.items()}
        missing = missing_by_model(r.landmarks, counts)
        same = {tuple(v) for v in missing.values()}
        if len(same) == 1:
            v = next(iter(same))
            print(f"  missing for the seven joint models: {'; '.join(v) if v else 'nothing'}")
        else:
            for m, v in missing.items():
                print(f"  missing for {m}: {'; '.join(v) if v else 'nothing'}")
    if chosen is not None and set(chosen.ignored) - used:
        print("labels not used:")
        print("\n".join(_grouped({k: v for k, v in chosen.ignored.items() if k not in used})))
    elif chosen is None:
        unused = {**lmap.ignored, **{u: "no lower-limb role" for u in lmap.unknown}}
        if unused:
            print("labels not used:")
            print("\n".join(_grouped(unused)))
    if failure:
        print(f"gojax markers: {failure.split(chr(10))[0].replace('FILE', str(path))}", file=sys.stderr)
    if args.write:
        if args.markerset is not None:
            ms = get_markerset(args.markerset)
        elif chosen is not None and chosen.name != "detected":
            ms = get_markerset(chosen.name)
        else:
            ms = markerset_from_labels(lmap, name=path.stem)
        have = set(ms.landmarks)
        req = LATERAL_REQUIRED if protocol_of(have) == "lateral-only" else REQUIRED
        lacking = [alts[0] for alts in req if not (set(alts) & have)]
        out = Path(args.write)
        try:
            out.write_text(to_toml(ms, missing=lacking), encoding="utf-8")
        except OSError as e:
            raise CommandLineError(f"cannot write {out}: {e.strerror or e}") from None
        print(
            f"wrote {out}: edit it (role = label"
            + (f"; fill in {', '.join(lacking)}" if lacking else "")
            + f"), then: gojax solve STATIC TRIAL --markerset {out}"
        )
        return 0
    return 2 if failure and chosen is None else 0
