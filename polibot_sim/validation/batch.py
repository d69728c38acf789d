"""Many bags, one command: ``polibot-sim validate BAG... | FOLDER`` on local processes (``--workers N``).

A folder that is not itself a bag stands for the bags directly inside it.  Each bag is validated alone, in
a process of its own (a pool of ``--workers``), exactly as ``validate BAG`` would: the same metrics, the
same report and MCAP when asked (one per bag, named after it).  A bag that cannot be used gives its row
the one-line reason and the command exits with status 2 after the others are done.  The summary is one
table, a row a bag and the totals, and the same as JSON.  (Clusters, e.g. Ray, are not covered here.)
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..errors import UserError

COLUMNS = (("E", "E %", "{:.2f}"), ("E_p", "E_p %", "{:.2f}"), ("E_psi_deg", "E_psi deg", "{:.2f}"),
           ("torque_rms_error_pct", "torque err %", "{:.1f}"), ("d_mea_m", "d_mea m", "{:.1f}"),
           ("duration_s", "s", "{:.1f}"))


def is_bag(path: Path) -> bool:
    """A rosbag2 bag: a directory with metadata.yaml or storage files, or a storage file itself."""
    p = Path(path)
    if p.is_file():
        return p.suffix in (".mcap", ".db3") or p.name == "metadata.yaml"
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.mcap")) or any(p.glob("*.db3")))


def expand_bags(paths) -> list[Path]:
    """The bags *paths* name: each bag itself, each folder that is not a bag as the bags directly in it."""
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if is_bag(p) or not p.is_dir():
            out.append(p)  # a missing path or a bad file: its row says why
            continue
        inner = sorted(q for q in p.iterdir() if is_bag(q))
        if not inner:
            raise UserError(f"{p}: neither a bag nor a folder of bags (no metadata.yaml, .mcap or .db3 in it "
                            "or in its subfolders)")
        out.extend(inner)
    names = [b.name for b in out]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise UserError(f"bags with the same name ({', '.join(dup)}): their reports would collide; rename one")
    return out


def is_batch(paths) -> bool:
    return len(paths) > 1 or not is_bag(Path(paths[0])) and Path(paths[0]).is_dir()


def validate_one(bag: str, model: str | None, terrain: str | None, profile, report: str | None,
                 mcap: str | None) -> dict:
    """Validate one bag (in a worker process); the row of the summary, with ``error`` when it failed."""
    from ..config import load_config
    from .validate import append_history, history_record, json_safe, validate_bag
    row = {"bag": str(bag), "name": Path(bag).name}
    try:
        cfg = load_config(model)
        v = validate_bag(bag, cfg, terrain=terrain, profile=profile)
        if report:
            from .report import write_report
            rd = Path(report) / v.name
            hist, rec = history_record(rd, v, str(model or "nominal"))
            write_report(rd, v, [h for h in hist if h.get("bag") == v.name])
            append_history(rd, rec)
        if mcap:
            from .mcap_export import write_mcap
            write_mcap(Path(mcap) / f"{v.name}.mcap", v, frame=profile.frames["world"] if profile else "map")
        row["metrics"] = json_safe(v.scalar_metrics())
    except UserError as err:
        row["error"] = str(err)
    return row


def validate_many(bags, *, model=None, terrain=None, profile=None, workers: int | None = None,
                  report=None, mcap=None) -> dict:
    """Every bag validated on a pool of *workers* local processes (default: one per core, at most one a bag);
    the rows in the order given, and the totals."""
    bags = [str(b) for b in bags]
    n = max(1, min(len(bags), workers or os.cpu_count() or 1))
    args = [(b, model, terrain, profile, report, mcap) for b in bags]
    if n == 1:
        rows = [validate_one(*a) for a in args]
    else:
        with ProcessPoolExecutor(max_workers=n) as pool:
            rows = list(pool.map(validate_one, *zip(*args)))
    return {"bags": rows, "totals": totals(rows), "workers": n}


def totals(rows: list[dict]) -> dict:
    ok = [r["metrics"] for r in rows if "metrics" in r]
    out = {"bags": len(rows), "validated": len(ok), "failed": len(rows) - len(ok),
           "distance_m": sum(m.get("d_mea_m", 0.0) for m in ok),
           "duration_s": sum(m.get("duration_s", 0.0) for m in ok)}
    for k in ("E", "E_p", "E_psi_deg", "torque_rms_error_pct"):
        vals = [m[k] for m in ok if m.get(k) is not None and math.isfinite(m[k])]
        if vals:
            out[f"{k}_mean"], out[f"{k}_max"] = sum(vals) / len(vals), max(vals)
    return out


def summary_table(res: dict) -> str:
    """One row a bag plus the totals (means; distance and time summed)."""
    rows = res["bags"]
    w = max([len(r["name"]) for r in rows] + [6])
    head = f"{'bag':<{w}}  " + "  ".join(f"{h:>12}" for _, h, _ in COLUMNS)
    lines = [head, "-" * len(head)]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['name']:<{w}}  error: {r['error']}")
            continue
        m = r["metrics"]
        lines.append(f"{r['name']:<{w}}  " + "  ".join(
            f"{fmt.format(m[k]) if m.get(k) is not None else '-':>12}" for k, _, fmt in COLUMNS))
    t = res["totals"]
    cells = []
    for k, _, fmt in COLUMNS:
        v = t.get(f"{k}_mean") if k not in ("d_mea_m", "duration_s") else t["distance_m" if k == "d_mea_m" else k]
        cells.append(f"{fmt.format(v) if v is not None else '-':>12}")
    lines += ["-" * len(head), f"{'total':<{w}}  " + "  ".join(cells)
              + f"   ({t['validated']} of {t['bags']} bags; E columns: means)"]
    return "\n".join(lines)


def baseline_summary(names, metrics) -> dict:
    """The summary of ``diagnose`` on several bags: each bag's baseline validation (the nominal model)."""
    rows = [{"bag": n, "name": n, "metrics": m} for n, m in zip(names, metrics)]
    return {"bags": rows, "totals": totals(rows)}
