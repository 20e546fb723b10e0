"""The stability map against the runs (``reproduce fig10``): each run's verdict by the stated
criterion of :func:`railcosim.runs.watch.verdict` (divergence, contact opened, growing
contact-force swing), the map's verdict of the same (configuration, H), and the table of both.

Agreement: where the map calls a (configuration, H) unstable the run must be unstable; where it
calls it stable the run must be stable *and* its error at most ``ERROR_BOUND``; where it finds
no instability but a predicted error above ``ERROR_BOUND`` (E: not counted as stable, its
boundedness not claimed) the run must not be both (unstable or its error above the bound);
an undetermined map verdict claims nothing.  The map's predicted
error (:func:`railcosim.runs.stability.window_error`) is set against the run's measured one.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .io.results import written
from .runs.stability import ERROR_BOUND

VERDICT = {"stable": 1, "unstable": -1, "unknown": 0}
SHORT = {1: "S", -1: "U", 0: "?", 2: "E"}  # E: not found unstable, error above ERROR_BOUND


def run_verdicts(paths: list[str]) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """Per result file: verdict (1 stable, -1 unstable, 0 unknown), its reason, the fraction of
    macro steps with the contact opened and the swing growth (late / early, NaN unknown)."""
    from .io.results import open_result
    from .runs.watch import verdict
    v, why, opened, growth = [], [], [], []
    for p in paths:
        with open_result(p) as ds:
            a = dict(ds.attrs)
        word, reason = verdict(a)
        v.append(VERDICT[word])
        why.append(reason)
        n = a.get("watch_macro_steps", 0)
        opened.append(a["watch_contact_opened"] / n if n else np.nan)
        early = a.get("watch_swing_early", 0)
        growth.append(a["watch_swing_late"] / early if early else np.nan)
    return np.array(v), why, np.array(opened), np.array(growth)


def _write_json(path: Path, data: dict) -> None:
    with written(path, overwrite=True) as tmp:
        tmp.write_text(json.dumps(data))


def mapped(case, Hs, out: Path, name: str, log, jobs: int = 2, orders=None,
           positions: int = 4) -> dict:
    """The stability map of ``case`` over ``Hs`` (:func:`railcosim.runs.stability.stability_map`,
    the paper's eight configurations x the extrapolation ``orders``), written to
    ``out/<name>.nc`` + ``.png`` and reused when ``out/<name>.json`` says it was made for the
    same case, H, orders and positions: ``{"labels", "verdict", "rho" (worst over the bay),
    "accuracy" (predicted error, -1 unknown)}``, in :data:`~railcosim.runs.stability.PAPER`
    order."""
    from .runs import stability as S
    # a map made with other verdict rules is not reused
    key = {"case": case.model_dump(mode="json"), "H": [float(h) for h in Hs],
           "orders": list(orders or []), "positions": positions,
           "rules": [S.RHO_MARGIN, S.GROWTH_STABLE, S.GROWTH_UNSTABLE, S.GROWTH, ERROR_BOUND,
                     S.WINDOW, S.MOVING_TIME, S.MOVING_CAP, S.PATH_POINTS, S.LONG_RUNS,
                     S.LONG_CAP, S.PATH_POSITIONS, S.PATH_DECAYED]}
    side = out / f"{name}.json"
    if side.exists():
        earlier = json.loads(side.read_text())
        if earlier.get("key") == key:
            log(f"  {name}: stability map (earlier run)")
            if (out / f"{name}.nc").exists():  # its figure drawn again by this code
                S.redraw_map(out / f"{name}.nc")
            return earlier["map"]
    log(f"  {name}: stability map over {len(Hs)} H ...")
    result = S.stability_map(case, np.asarray(Hs, float), positions, orders, jobs=jobs)
    S.write_map(result, out / f"{name}.nc")
    data = {"labels": result.labels, "verdict": result.verdict().tolist(),
            "rho": np.nan_to_num(result.worst, nan=-1.0).tolist(),
            "accuracy": np.nan_to_num(result.accuracy, nan=-1.0, posinf=1e300).tolist(),
            "wall": result.wall}
    _write_json(side, {"key": key, "map": data})
    log(f"  {name}: mapped in {result.wall:.0f} s")
    return data


def agreement(map_v: np.ndarray, run_v: np.ndarray, err: np.ndarray) -> np.ndarray:
    """1 agree, -1 disagree, 0 no claim (module docstring)."""
    ok_stable = (run_v == 1) & np.isfinite(err) & (err <= ERROR_BOUND)
    return np.where(map_v == -1, np.where(run_v == -1, 1, -1),
                    np.where(map_v == 1, np.where(ok_stable, 1, -1),
                             np.where(map_v == 2, np.where(ok_stable, -1, 1), 0)))


def summary(map_v: np.ndarray, run_v: np.ndarray, err: np.ndarray) -> str:
    """The four claims of the map, counted: unstable -> unstable run, stable -> stable run,
    stable -> error within ``ERROR_BOUND``, error above the bound (E, not stable) -> the run
    unstable or its error above the bound."""
    u, st, e = map_v == -1, map_v == 1, map_v == 2
    ok_err = np.isfinite(err) & (err <= ERROR_BOUND)
    bad_run = (run_v == -1) | ~ok_err
    return (f"Map unstable, run unstable: {int(np.sum(u & (run_v == -1)))} of {int(u.sum())}; "
            f"map stable, run stable: {int(np.sum(st & (run_v == 1)))} of {int(st.sum())}; "
            f"map stable, run error <= {ERROR_BOUND:.0%}: {int(np.sum(st & ok_err))} of "
            f"{int(st.sum())}; map E (predicted error > {ERROR_BOUND:.0%}), run "
            f"unstable or error > {ERROR_BOUND:.0%}: {int(np.sum(e & bad_run))} of "
            f"{int(e.sum())}; undetermined: {int(np.sum(map_v == 0))}")


def table(labels: list[str], Hs, map_v, rho, run_v, why, err) -> str:
    """Markdown: a row per configuration, a column per H; cell ``map/run error`` (S stable,
    U unstable, E not found unstable, a predicted error above ``ERROR_BOUND``, ? undetermined or
    unknown), a disagreement in bold; then each disagreement."""
    agree = agreement(map_v, run_v, err)
    head = "| configuration | " + " | ".join(f"{h:.0e}" for h in Hs) + " |"
    lines = [head, "|---" * (len(Hs) + 1) + "|"]
    for k, lab in enumerate(labels):
        cells = []
        for j in range(len(Hs)):
            e = "div" if not np.isfinite(err[k, j]) else f"{err[k, j]:.1e}"
            cell = f"{SHORT[int(map_v[k, j])]}/{SHORT[int(run_v[k, j])]} {e}"
            cells.append(f"**{cell}**" if agree[k, j] == -1 else cell)
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    bad = [(k, j) for k in range(len(labels)) for j in range(len(Hs)) if agree[k, j] == -1]
    n_claim = int(np.sum(agree != 0))
    lines.append(f"\nCell: map verdict / run verdict, run error (max |rail deflection error| / "
                 f"max |monolithic| at 0.2 s); bold: they disagree. Map (railcosim.runs."
                 "stability): U unstable (a growth of the map, frozen at a contact position, "
                 "along the path or in the long test, compounded over the run's t_end / H "
                 "macro steps beyond the run's growth criterion), S stable with a predicted "
                 "error (a co-simulated "
                 f"window against the monolithic) <= {ERROR_BOUND:.0%}, E not found unstable "
                 "(frozen, along the path, and over twice the run's macro steps) with a "
                 "predicted error above it: not counted as stable, its boundedness not claimed. "
                 f"{summary(map_v, run_v, err)}"
                 f". In all, {n_claim - len(bad)} of the {n_claim} (configuration, H) the map "
                 "decides agree" + (":" if bad else "."))
    words = {1: "stable", -1: "unstable", 2: f"E, predicted error > {ERROR_BOUND:.0%}"}
    for k, j in bad:
        if map_v[k, j] == 1:
            what = why[k][j] or f"error {err[k, j]:.1e} > {ERROR_BOUND:.0%}"
        elif map_v[k, j] == 2:
            what = f"stable, error {err[k, j]:.1e}"
        else:
            what = f"the run stays bounded, error {err[k, j]:.1e}"
        lines.append(f"- {labels[k]}, H = {Hs[j]:.0e} s: map {words[int(map_v[k, j])]} (worst "
                     f"spectral radius {rho[k, j]:.4g}), run: {what}")
    return "\n".join(lines) + "\n"


def predicted(labels: list[str], Hs, map_v, acc, run_v, err) -> str:
    """Markdown: the map's predicted error against the run's measured one, per (configuration,
    H) the map does not call unstable, with their ratio (measured / predicted); then its range
    over the stable runs per split (the second word of the label)."""
    lines = ["| configuration | H [s] | map | predicted | measured | measured / predicted |",
             "|---|---|---|---|---|---|"]
    ratios: dict[str, list[float]] = {}
    for k, lab in enumerate(labels):
        for j, H in enumerate(Hs):
            if map_v[k, j] not in (1, 2) or not acc[k, j] > 0:
                continue
            r = err[k, j] / acc[k, j] if np.isfinite(err[k, j]) else np.inf
            if run_v[k, j] == 1:
                ratios.setdefault(lab.split()[1], []).append(r)
            m = "div" if not np.isfinite(err[k, j]) else f"{err[k, j]:.2e}"
            lines.append(f"| {lab} | {H:.0e} | {SHORT[int(map_v[k, j])]}/"
                         f"{SHORT[int(run_v[k, j])]} | {acc[k, j]:.2e} | {m} | {r:.2g} |")
    lines.append("")
    for split, rs in ratios.items():
        lines.append(f"Stable runs, {split} split: measured / predicted {min(rs):.2g} .. "
                     f"{max(rs):.2g} over {len(rs)} (configuration, H).")
    return "\n".join(lines) + "\n"
