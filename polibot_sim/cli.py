"""``polibot-sim``: the command-line front end (thin: parsing, printing, files).

    polibot-sim scenario NAME [--suspension locked|unlocked|both] [--speed V] [--out DIR] [--json FILE]
    polibot-sim scenario --all [--out DIR] [--json FILE]
    polibot-sim scenario [NAME] --sensitivity [--unknowns U,U] [--pairs] [--workers N] [--out DIR] [--json FILE]
    polibot-sim static [--json FILE]
    polibot-sim model [--terrain T] [--suspension S] [--xml FILE] [--urdf FILE]
    polibot-sim terrain NAME [--iso-class F] [--seed N] [--length L]
    polibot-sim world FILE|vineyard       (a world YAML: checks it and prints its facts)

Bad input prints one line ``polibot-sim: error: ...`` and exits with status 2.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

from . import limits
from .errors import UserError


# -- argument checks: every bad value one line, exit 2, before any work ------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (argparse prints the usage first) and exit status 2."""

    def error(self, message):
        self.exit(2, f"polibot-sim: error: {self.prog.removeprefix('polibot-sim').strip() or 'usage'}: {message}\n")


def _number(text: str, what: str, lo: float | None = None, strict: bool = False, integer: bool = False):
    try:
        x = int(text) if integer else float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}; "
                                         f"expected {what}") from None
    if not math.isfinite(x) or (lo is not None and (x <= lo if strict else x < lo)):
        raise argparse.ArgumentTypeError(f"{text!r} is out of range; expected {what}")
    return x


def _cutoff(text: str) -> float:
    return _number(text, "a bandwidth >= 0 Hz (0: raw data)", lo=0.0)


def _seed(text: str) -> int:
    return _number(text, "a seed >= 0", lo=0, integer=True)


def _workers(text: str) -> int:
    return _number(text, "at least 1 process", lo=1, integer=True)


def _count(text: str) -> int:
    return _number(text, "a whole number >= 1", lo=1, integer=True)


def _copies(text: str) -> int:
    return _number(text, "a whole number >= 2", lo=2, integer=True)


def _positive(text: str) -> float:
    return _number(text, "a finite number > 0", lo=0.0, strict=True)


def _finite(text: str) -> float:
    return _number(text, "a finite number")


def _effect_names(names: list[str] | None) -> list[str] | None:
    """The --effect names, each known to the catalog and given once."""
    if not names:
        return names
    from .effects import catalog
    known = catalog()
    seen: set[str] = set()
    for n in names:
        if n not in known:
            raise UserError(f"--effect: unknown effect '{n}'; expected one of {', '.join(known)}")
        if n in seen:
            raise UserError(f"--effect {n} is given twice; give each effect once")
        seen.add(n)
    return list(names)


OUTPUTS = {"json": "file", "report": "folder", "out": "folder", "save": "file", "xml": "file", "urdf": "file",
           "mcap": "file"}  # option -> kind


def _check_writable(option: str, path: str, kind: str) -> None:
    """Fail before the run, not after it, when an output path cannot be written: a file where a folder is
    wanted or the other way round, a parent that is a file, a place nothing can be created in (/proc, a
    read-only mount)."""
    p = Path(path)
    if kind == "file" and (p.is_dir() or str(path).endswith(("/", "\\"))):
        raise UserError(f"--{option} {path}: is a folder; expected a file name")
    if kind == "folder" and p.exists() and not p.is_dir():
        raise UserError(f"--{option} {path}: is a file; expected a folder")
    base = p if kind == "folder" else p.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise UserError(f"--{option} {path}: {base} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise UserError(f"--{option} {path}: cannot write in {base} ({exc.strerror or exc})") from None


def _inputs(args) -> list[Path]:
    """Every path the command reads: its bags (and --check bags), --config, --model, --profile."""
    paths = list(getattr(args, "bag", None) or []) + list(getattr(args, "check", None) or [])
    paths += [getattr(args, k, None) for k in ("config", "model", "profile")]
    return [Path(p) for p in paths if p]


def _real(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):  # a symlink loop: compared as given
        return p.absolute()


def check_not_an_input(option: str, path, inputs, what: str = "") -> None:
    """An output that would overwrite an input, or write into an input bag's folder, is refused (UserError):
    ``validate BAG --json BAG/metadata.yaml`` would replace the bag's metadata."""
    from .validation.batch import is_bag
    out = _real(Path(path))
    for i in inputs:
        src = _real(Path(i))
        # the bag folder an input is or names (BAG, BAG/metadata.yaml, BAG/BAG_0.mcap beside its metadata.yaml)
        bag = src if src.is_dir() else src.parent if src.name == "metadata.yaml" or (
            src.suffix in (".mcap", ".db3") and (src.parent / "metadata.yaml").is_file()) else None
        inside_bag = bag is not None and (out == bag or bag in out.parents) and is_bag(bag)
        if out == src or inside_bag:
            how = "is" if out == src else "is inside"
            raise UserError(f"{option} {limits.path_text(path)}{what}: {how} the input {limits.path_text(i)}; "
                            "an output must not overwrite or go into an input: give another path")


def _check_outputs(args) -> None:
    inputs = _inputs(args)
    for option, kind in OUTPUTS.items():
        value = getattr(args, option, None)
        if value:
            if (what := limits.special(value)) is not None:
                raise UserError(f"--{option} {limits.path_text(value)}: is {what}; an output must be a regular "
                                f"{kind} or a new name")
            check_not_an_input(f"--{option}", value, inputs)
            _check_writable(option, value, kind)


def _progress(desc: str, enabled: bool):
    if not enabled:
        return None, None
    from tqdm import tqdm
    bar = tqdm(total=100, desc=desc, leave=False, file=sys.stderr, bar_format="{desc} {percentage:3.0f}%|{bar}|")

    def cb(frac: float) -> None:
        bar.n = int(frac * 100)
        bar.refresh()
    return cb, bar


def _load_cfg(path):
    from .config import load_config
    return load_config(path)


def _skid_section(cfg, out, no_plots: bool) -> list[str]:
    """Steady skid steering, straight to pivot at two speeds, twin vs theory (issue 10): table (+ PNG)."""
    from .physics.track import track_model
    from .scenarios.report import plot_skid, skid_table
    from .scenarios.skid import skid_sweep
    if track_model(cfg) != "janosi":
        return []
    rows = skid_sweep(cfg)
    table = skid_table(rows)
    print("\n" + table, flush=True)
    parts = [table]
    if out is not None and not no_plots:
        parts.append(f"\n![skid steering]({plot_skid(rows, out / 'skid_steering.png').name})\n")
    return parts


def _soil_section(cfg, out, no_plots: bool, soil: str = "sandy_loam") -> list[str]:
    """Pull against slip on soil, twin vs Wong's closed form (issue 22): table (+ PNG)."""
    from .scenarios.report import plot_pull_slip
    from .scenarios.soil import pull_slip_sweep, pull_slip_table
    rows = pull_slip_sweep(soil, cfg)
    table = pull_slip_table(rows)
    print("\n" + table, flush=True)
    parts = [table]
    if out is not None and not no_plots:
        parts.append(f"\n![pull against slip on {soil}]({plot_pull_slip(rows, out / f'pull_slip_{soil}.png').name})\n")
    return parts


def cmd_sensitivity(args, cfg) -> int:
    """``scenario --sensitivity``: the paper-table entries under each unknown the paper's text leaves out."""
    from .scenarios.report import write_json, write_text_atomic
    from .scenarios.runner import CHALLENGING
    from .scenarios.sensitivity import plot_sensitivity, run_sensitivity, sensitivity_table

    clash = [opt for opt, given in (("--all", args.all), ("--speed", args.speed is not None),
                                    ("--cutoff", args.cutoff is not None), ("--suspension", args.suspension != "both"))
             if given]
    if clash:
        raise UserError(f"--sensitivity runs both suspension states at each scenario's own speed and bandwidth; "
                        f"drop {', '.join(clash)} (it takes a NAME, --unknowns, --pairs, --workers, --out, --json, "
                        "--no-plots and --quiet)")
    names = [args.name] if args.name else list(CHALLENGING)
    unknowns = [u.strip() for u in args.unknowns.split(",")] if args.unknowns is not None else None
    if unknowns is not None and not all(unknowns):
        raise UserError(f"--unknowns {args.unknowns!r} has an empty name; expected comma-separated unknowns")
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(desc="sensitivity runs", leave=False, file=sys.stderr)

    def cb(done, total):
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()
    try:
        s = run_sensitivity(cfg, names, unknowns, workers=args.workers or 2, progress=cb, pairs=args.pairs)
    finally:
        if bar is not None:
            bar.close()
    table = sensitivity_table(s)
    print(table)
    if args.out:
        out = Path(args.out)
        png = None if args.no_plots else plot_sensitivity(s, out / "sensitivity.png")
        write_text_atomic(out / "sensitivity.md", "# Tables V-VIII under the unknowns the paper's text leaves out\n\n"
                          + table + (f"\n\n![sensitivity]({png.name})\n" if png else "\n"))
        print(f"\nwrote {out / 'sensitivity.md'}", file=sys.stderr)
    if args.json:
        write_json(s.as_json(), Path(args.json))
    return 0


def cmd_scenario(args) -> int:
    from .scenarios.report import plot_scenario, scenario_table, write_json, write_text_atomic
    from .scenarios.runner import CHALLENGING, SCENARIOS, get_scenario

    cfg = _load_cfg(args.config)
    if args.sensitivity:
        return cmd_sensitivity(args, cfg)
    if args.unknowns is not None or args.pairs:
        raise UserError("--unknowns and --pairs apply to --sensitivity")
    if args.all:
        names = list(SCENARIOS)
        states = ("locked", "unlocked")
    else:
        if not args.name:
            raise UserError("scenario: give a NAME or --all; names: " + ", ".join(SCENARIOS))
        get_scenario(args.name)
        names = [args.name]
        states = ("locked", "unlocked") if args.suspension == "both" else (args.suspension,)
    if args.speed is not None and len(names) > 1:
        raise UserError("--speed applies to one scenario, not --all")
    out = Path(args.out) if args.out else None
    show = not args.quiet and sys.stderr.isatty()
    all_json, sections = [], []
    runs = _scenario_runs(cfg, [(n, st) for n in names for st in states], args, show)
    for name in names:
        res = {st: runs[(name, st)] for st in states}
        all_json += [res[st].as_json() for st in states]
        table = scenario_table(res)
        sections.append(table)
        print(table + "\n", flush=True)
        if out is not None and not args.no_plots:
            png = plot_scenario(res, out / f"{name}.png")
            sections.append(f"\n![{name}]({png.name})\n")
    if args.all:
        from .scenarios.paper import QUANTITY_NAMES, paper_ratio, ratio_quantity
        ratio = ["### Suspension benefit in the challenging scenarios", "",
                 "| scenario | RMS unlocked/locked (twin) | paper |", "|---|---|---|"]
        by = {(j["scenario"], j["suspension"]): j for j in all_json}
        for n in CHALLENGING:
            rq = ratio_quantity(n)
            q = QUANTITY_NAMES[rq]
            r = by[(n, "unlocked")]["rms"][q] / by[(n, "locked")]["rms"][q]
            pr = paper_ratio(n, rq)
            ratio.append(f"| {n} | {r:.2f} | {pr:.2f} |")
        print("\n".join(ratio))
        sections.append("\n".join(ratio))
        sections += _skid_section(cfg, out, args.no_plots)
        sections += _soil_section(cfg, out, args.no_plots)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        summary = out / "summary.md"
        write_text_atomic(summary, "# polibot_sim scenarios beside the paper (Tables V-VIII, Fig. 9)\n\n"
                          + "\n\n".join(sections) + "\n")
        print(f"\nwrote {summary}", file=sys.stderr)
    if args.json:
        write_json(all_json if len(all_json) > 1 else all_json[0], Path(args.json))
    return 0


def _scenario_run(cfg, name, state, speed, cutoff):
    from .scenarios.runner import run_scenario
    return run_scenario(name, state, cfg, speed=speed, cutoff=cutoff)


def _scenario_runs(cfg, runs, args, show: bool) -> dict:
    """The scenario runs (name, suspension) -> result: one at a time with its progress bar, or several in
    ``--workers`` processes (default 2) with one bar over the runs; each through the simulation cache."""
    from .scenarios.runner import run_scenario
    workers = min(len(runs), args.workers or 2)
    if workers <= 1:
        out = {}
        for name, st in runs:
            cb, bar = _progress(f"{name} [{st}]", show)
            try:
                out[(name, st)] = run_scenario(name, st, cfg, speed=args.speed, progress=cb, cutoff=args.cutoff)
            finally:
                if bar is not None:
                    bar.close()
        return out
    from concurrent.futures import as_completed
    from tqdm import tqdm

    from .scenarios.runner import get_scenario

    def simulated_s(run):  # the longest runs first, so that the workers end together
        sc = get_scenario(run[0])
        return -sc.distance / (args.speed or sc.speed)
    with limits.pool(workers) as ex:
        futs = {ex.submit(_scenario_run, cfg, name, st, args.speed, args.cutoff): (name, st)
                for name, st in sorted(runs, key=simulated_s)}
        with tqdm(total=len(futs), desc=f"scenario runs ({workers} processes)", unit="run", leave=False,
                  file=sys.stderr, disable=not show) as bar:
            out = {}
            for f in as_completed(futs):
                out[futs[f]] = f.result()
                bar.set_postfix_str(" ".join(futs[f]))
                bar.update()
    return out


def cmd_static(args) -> int:
    from .scenarios.report import static_table, write_json
    from .scenarios.static_tests import run_static_tests

    cfg = _load_cfg(args.config)
    res = run_static_tests(cfg, alpha_deg=args.alpha)
    print(static_table(res))
    if args.json:
        write_json(res.as_json(), Path(args.json))
    return 0


def cmd_model(args) -> int:
    from .model.builder import build_model, model_xml, static_setup
    from .terrain import make_terrain

    cfg = _load_cfg(args.config)
    terrain = make_terrain(args.terrain, mu=cfg["contact.mu_static"])
    m, info = build_model(cfg, terrain, args.suspension)
    st = static_setup(cfg)
    cm = info.contact_mapping
    print(f"model: {m.nbody - 1} bodies, {m.nv} dof, {m.ngeom} geoms, timestep {m.opt.timestep:g} s, "
          f"suspension {args.suspension}, terrain {terrain.name}")
    print(f"mass {sum(m.body_mass):.3f} kg; belt tension at rest {st['belt_tension']['left']:.1f} N "
          f"(target {cfg['track.initial_tension']:g} N), "
          f"tensioner reference {st['tensioner_ref']['left'] * 1e3:.1f} mm")
    print("contact mapping (Eq. 9-10 -> MuJoCo): "
          + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in cm.items()))
    if args.xml:
        xml = model_xml(cfg, terrain, args.suspension)  # the MJCF of the model above (MjSpec.to_xml)
        from .scenarios.report import write_text_atomic
        write_text_atomic(Path(args.xml), xml)
        print(f"wrote {args.xml}")
    if args.urdf:
        from .model.urdf import urdf_from_model
        from .sensors.suite import SPROCKET_JOINTS
        out = Path(args.urdf)
        from .scenarios.report import write_text_atomic
        write_text_atomic(out, urdf_from_model(m, list(SPROCKET_JOINTS) + list(info.suspension_joints)))
        print(f"wrote {out} (URDF: base_link, imu_link, gps_link, gps_aux_link, sprocket and suspension joints)")
    return 0


def cmd_terrain(args) -> int:
    from .terrain import make_terrain

    params = {}
    if args.iso_class:
        params["iso_class"] = args.iso_class
    if args.seed is not None:
        params["seed"] = args.seed
    if args.length is not None:
        params["length"] = args.length
    t = make_terrain(args.name, **params)
    print(f"{t.name}: {t.description}")
    for k, v in t.facts.items():
        print(f"  {k}: {v}")
    return 0


def cmd_world(args) -> int:
    """A world YAML (polibot_sim.terrain.vineyard), or a shipped world's name: checked, its facts printed."""
    from .terrain.vineyard import load_world, shipped_world, shipped_world_names, world_facts
    path = shipped_world(args.file) if args.file in shipped_world_names() else args.file
    w = load_world(path)
    print(f"{w.name}: {w.description}")
    for k, v in world_facts(w).items():
        print(f"  {k}: {v}")
    return 0


def cmd_validate(args) -> int:
    from .validation.report import write_report
    from .validation.validate import append_history, history_record, json_safe, validate_bag
    from .scenarios.report import write_json

    from .cli_bags import bag_profile, validate_batch
    from .validation.batch import is_batch
    prof = bag_profile(args)
    if is_batch(args.bag):
        return validate_batch(args, prof)
    if args.mcap and Path(args.mcap).is_dir():  # before the work, not after
        raise UserError(f"--mcap {args.mcap}: is a folder; expected the name of the .mcap file to write")
    cfg = _load_cfg(args.model)
    v = validate_bag(args.bag[0], cfg, terrain=args.terrain, profile=prof)
    m = v.metrics
    print(f"{v.name}: E = {m['E']:.2f} %, E_p = {m['E_p']:.2f} %, E_psi = {m['E_psi_deg']:.2f} deg "
          f"(d_mea {m['d_mea_m']:.2f} m; {m['samples_used']} samples used, {m['samples_excluded_near_origin']} "
          f"within {m['ep_min_radius_m']:g} m of the origin left out)")
    if "torque_rms_error_Nm" in m and "torque_rms_error_pct" in m:
        print(f"  summed motor torque (Eq. 11, straight driving): RMS error {m['torque_rms_error_Nm']:.4f} N m "
              f"({m['torque_rms_error_pct']:.1f} %)")
    if "vertical_acc_rms_mea" in m and "vertical_acc_rms_sim" in m:
        print(f"  vertical acceleration RMS: measured {m['vertical_acc_rms_mea']:.3f}, simulated "
              f"{m['vertical_acc_rms_sim']:.3f} m/s^2")
    print(f"  simulated {m['duration_s']:.1f} s in {m['sim_wall_s']:.2f} s "
          f"({m['duration_s'] / max(m['sim_wall_s'], 1e-9):.0f}x real time)")
    for line in v.notes:
        print(f"  bag: {line}")
    if args.report:  # the report first: history.jsonl gets this run only once its report is written
        rd = Path(args.report)
        hist, rec = history_record(rd, v, str(args.model or "nominal"))
        write_report(rd, v, [h for h in hist if h.get("bag") == v.name])
        print(f"wrote {rd / 'report.html'}", file=sys.stderr)
    if args.mcap:
        from .validation.mcap_export import write_mcap
        print(f"wrote {write_mcap(args.mcap, v, frame=prof.frames['world'])} (Foxglove: config/foxglove_layout.json)",
              file=sys.stderr)
    if args.json:
        write_json(json_safe({k: m[k] for k in m if k not in ("effects",)} | {"bag": str(args.bag[0]),
                   "effects": m.get("effects", [])}), Path(args.json))
    if args.report:
        append_history(rd, rec)
    return 0


def _cases(bags, terrain, args=None):
    """The bags, read through the bag profile of *args* (--remap, --profile), each limited to its longest
    stretch of encoder data; the reader's word on what it skipped (truncation, corrupt chunks, clocks, gaps)
    is printed for each."""
    from .bags.profile import read_profiled
    from .cli_bags import bag_profile
    from .diagnosis.diagnose import BagCase
    from .validation.validate import longest_encoder_stretch
    prof = bag_profile(args)
    cases = []
    for b in bags:
        fd, note = longest_encoder_stretch(read_profiled(b, prof))
        for line in fd.summary():
            if line.lstrip().startswith(("truncated:", "note:")):
                print(f"  bag {Path(b).name}: {line.strip()}")
        if note:
            print(f"  bag {Path(b).name}: note: {note}")
        cases.append(BagCase(Path(b).name, fd, terrain))
    return cases


def _sim_cache(args):
    """The simulation cache of a command: the user's (polibot_sim.cache.default_root), or none with --no-cache."""
    from .cache import SimCache
    return SimCache(None) if getattr(args, "no_cache", False) else SimCache.default()


def _cache_line(c: dict) -> str:
    spec = f", and {c['speculative']} ahead of need" if c.get("speculative") else ""
    if c["dir"] is None:
        return f"simulation cache: off; {c['simulated']} simulations run{spec}"
    if c["reused"]:
        return (f"simulation cache: reused {c['reused']} simulations of this bag's earlier runs "
                f"(null copies, baselines, evaluations), ran {c['simulated']}{spec} ({c['dir']})")
    return f"simulation cache: nothing to reuse; ran {c['simulated']} simulations{spec}, stored in {c['dir']}"


def cmd_diagnose(args) -> int:
    import time as _time
    from .diagnosis.diagnose import diagnose
    from .diagnosis.report import write_diagnosis_report
    from .scenarios.report import write_json
    from .validation.validate import json_safe

    from .validation.batch import baseline_summary, expand_bags, summary_table
    cfg = _load_cfg(args.model)
    cases = _cases(expand_bags(args.bag), args.terrain, args)
    t0 = _time.perf_counter()
    cache = _sim_cache(args)
    res = diagnose(cases, cfg, effects=args.effect or None, workers=args.workers, max_effects=args.max_effects,
                   null_copies=args.null_copies, next_run=not args.no_next_run, cache=cache)
    wall = _time.perf_counter() - t0
    print(_cache_line(res.cache), flush=True)
    from .diagnosis.report import print_diagnosis
    print_diagnosis(res, cases, wall)
    summary = None
    if len(cases) > 1:  # one row a bag plus the totals
        summary = baseline_summary([c.name for c in cases], res.baseline)
        print(summary_table(summary))
    if args.report:
        write_diagnosis_report(Path(args.report), res, cases)
        print(f"wrote {Path(args.report) / 'diagnosis.html'}", file=sys.stderr)
    if args.json:
        out = res.as_dict()
        out["wall_s"] = wall
        if len(cases) > 1:
            out["summary"] = summary
        write_json(json_safe(out), Path(args.json))
    return 0


def cmd_fit(args) -> int:
    from .diagnosis.diagnose import fit_model
    from .scenarios.report import write_text_atomic
    from .validation.validate import model_effects
    import yaml

    cfg = _load_cfg(args.model)
    cases = _cases(args.bag, args.terrain, args)
    checks = _cases(args.check, args.terrain, args) if args.check else []  # a bad --check bag fails before the fit
    base = model_effects(cfg)
    cache = _sim_cache(args)
    r0, s0, p0 = cache.reused, cache.simulated, cache.speculative
    fit = fit_model(cases, cfg, args.effect, base, cache=cache)
    effs = fit.effects
    print(_cache_line({"reused": cache.reused - r0, "simulated": cache.simulated - s0,
                       "speculative": cache.speculative - p0,
                       "dir": None if cache.root is None else str(cache.root)}), flush=True)
    for k, v in fit.params.items():
        print(f"{k} = {v:.5g}  (95 % CI {fit.ci[k][0]:.4g} .. {fit.ci[k][1]:.4g})")
    for v in fit.validations:
        m = v.metrics
        print(f"{v.name}: E {m['E']:.2f} %, E_p {m['E_p']:.2f} %, E_psi {m['E_psi_deg']:.2f} deg"
              + (f", torque {m['torque_rms_error_pct']:.1f} %" if "torque_rms_error_pct" in m else ""))
    if checks:
        from .validation.validate import validate_data
        for c in checks:
            b = validate_data(c.fd, cfg, base, name=c.name, terrain=c.terrain).metrics
            f = validate_data(c.fd, cfg, base + effs, name=c.name, terrain=c.terrain).metrics
            print(f"check on {c.name} (not fitted): " + ", ".join(
                f"{k} {b[k]:.2f} -> {f[k]:.2f}" for k in ("E", "E_p", "E_psi_deg", "torque_rms_error_pct") if k in b))
    doc = cfg.to_yaml_dict()
    keep = [e for e in base if e.name not in {x.name for x in effs}]
    doc["effects"] = [e.as_dict() for e in keep + effs]
    out = Path(args.save)
    header = (f"# polibot_sim model config written by `polibot-sim fit` from {', '.join(args.bag)}\n"
              f"# effects fitted: {', '.join(args.effect)}\n")
    write_text_atomic(out, header + yaml.safe_dump(doc, sort_keys=False))
    print(f"wrote {out}")
    return 0


def cmd_effects(args) -> int:
    from .effects import catalog
    for name, cls in catalog().items():
        ps = ", ".join(f"{p.name} [{p.unit}] {p.lo:g}..{p.hi:g} (off {p.off:g})" for p in cls.params)
        print(f"{name:<24} {cls.kind:<12} drives {cls.metric:<22} {ps}")
        print(f"{'':<24} {cls.meaning}")
    return 0


def _add_scenario_parser(sub) -> None:
    """The ``scenario`` subcommand's arguments."""
    s = sub.add_parser("scenario", help="run a paper scenario and print its table beside the paper's")
    s.add_argument("name", nargs="?", help="bump, bump_0.25, ditch, step, iso, strips_0.1, strips_0.2, flat")
    s.add_argument("--all", action="store_true", help="every scenario, both suspension states, one summary")
    s.add_argument("--suspension", choices=("locked", "unlocked", "both"), default="both")
    s.add_argument("--speed", type=_finite, default=None, help="override the scenario speed (m/s)")
    s.add_argument("--cutoff", type=_cutoff, default=None,
                   help="acceleration measurement bandwidth, Hz (0: raw; default: half the contact mode, 16.8 Hz)")
    s.add_argument("--out", default=None, help="folder for PNG plots and summary.md")
    s.add_argument("--json", default=None, help="write the numbers as JSON")
    s.add_argument("--no-plots", action="store_true")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.add_argument("--sensitivity", action="store_true",
                   help="the paper-table RMS values with each unknown the paper's text leaves out moved over its "
                        "range (config scenarios.unknowns); NAME limits it to one scenario")
    s.add_argument("--unknowns", default=None,
                   help="comma-separated unknowns for --sensitivity (default: all): the keys of config "
                        "scenarios.unknowns, and rms_window")
    s.add_argument("--pairs", action="store_true",
                   help="--sensitivity also moves each two unknowns together, to the four corners of their ranges")
    s.add_argument("--workers", type=_workers, default=None,
                   help="processes for --all and --sensitivity (default 2; 1: one run at a time)")
    s.set_defaults(func=cmd_scenario)


def build_parser() -> argparse.ArgumentParser:
    from .cli_bags import add_bag_options
    p = _Parser(prog="polibot-sim", description="POLIBOT digital twin")
    p.add_argument("--config", default=None, help="robot config YAML (default: the bundled config/polibot.yaml)")
    p.add_argument("--version", action="version", version="polibot-sim 0.1.0")
    sub = p.add_subparsers(dest="cmd", required=True)
    _add_scenario_parser(sub)
    s = sub.add_parser("static", help="virtual static tests of paper 3.1 (Tables II-III)")
    s.add_argument("--alpha", type=_finite, default=15.0, help="tilt angle of the z_G test, deg")
    s.add_argument("--json", default=None)
    s.set_defaults(func=cmd_static)
    s = sub.add_parser("model", help="build the model and print its facts (contact mapping, tension)")
    s.add_argument("--terrain", default="flat")
    s.add_argument("--suspension", choices=("locked", "unlocked"), default="unlocked")
    s.add_argument("--xml", default=None, help="write the MJCF to this file")
    s.add_argument("--urdf", default=None, help="write the URDF (as the simulator's /robot_description) to this file")
    s.set_defaults(func=cmd_model)
    s = sub.add_parser("validate", help="validate the model against a field bag: E, E_p, E_psi (paper 3.2)")
    s.add_argument("bag", nargs="+", help="a bag; several bags or a folder of bags give one summary table")
    s.add_argument("--workers", type=_workers, default=None,
                   help="several bags: local processes (default: one per core, at most one a bag); with "
                        "--engine ray and no RAY_ADDRESS, the CPUs of the local Ray")
    s.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="several bags: local processes, or Ray tasks on the cluster at RAY_ADDRESS (unset: a "
                        "local Ray started for the run); Ray is the extra pip install .[cluster]")
    s.add_argument("--model", default=None, help="model config (default: the nominal config/polibot.yaml)")
    s.add_argument("--terrain", default=None, help="terrain of the run (default: from the bag's name; flat)")
    s.add_argument("--report", default=None, help="folder for report.html, its PNGs, metrics.json and history")
    s.add_argument("--json", default=None)
    s.add_argument("--mcap", default=None, metavar="FILE",
                   help="write the comparison as one MCAP for Foxglove (paths, fixes, errors, phases); "
                        "several bags: a folder, one BAG.mcap each")
    add_bag_options(s)
    s.set_defaults(func=cmd_validate)
    s = sub.add_parser("diagnose", help="rank the catalog's effects by how much of the validation error each removes")
    s.add_argument("bag", nargs="+", help="bags (or folders of bags), diagnosed together; a row a bag in the summary")
    s.add_argument("--model", default=None)
    s.add_argument("--terrain", default=None)
    s.add_argument("--effect", action="append", default=None, help="only these effects")
    s.add_argument("--workers", type=_workers, default=2, help="parallel processes for the candidate fits")
    s.add_argument("--max-effects", type=_count, default=4, help="at most this many effects in the model (stepwise)")
    s.add_argument("--null-copies", type=_copies, default=6,
                   help="nominal-model copies of each bag behind the significance test (at least 2)")
    s.add_argument("--no-next-run", action="store_true", help="no recommendation of a separating run")
    s.add_argument("--report", default=None)
    s.add_argument("--json", default=None)
    add_bag_options(s)
    s.add_argument("--no-cache", action="store_true",
                   help="do not reuse or store simulations (the cache: $POLIBOT_CACHE/sims, see the README)")
    s.set_defaults(func=cmd_diagnose)
    s = sub.add_parser("fit", help="fit effects to bags and save a model config that includes them")
    s.add_argument("bag", nargs="+")
    s.add_argument("--effect", action="append", required=True)
    s.add_argument("--model", default=None)
    s.add_argument("--terrain", default=None)
    s.add_argument("--save", required=True)
    s.add_argument("--check", nargs="*", default=[], help="bags to validate the fitted model on (not fitted)")
    add_bag_options(s)
    s.add_argument("--no-cache", action="store_true",
                   help="do not reuse or store simulations (the cache: $POLIBOT_CACHE/sims, see the README)")
    s.set_defaults(func=cmd_fit)
    s = sub.add_parser("effects", help="list the effects catalog")
    s.set_defaults(func=cmd_effects)
    s = sub.add_parser("terrain", help="build a terrain and print its facts (e.g. the ISO profile RMS)")
    s.add_argument("name")
    s.add_argument("--iso-class", default=None)
    s.add_argument("--seed", type=_seed, default=None)
    s.add_argument("--length", type=_positive, default=None)
    s.set_defaults(func=cmd_terrain)
    s = sub.add_parser("world", help="check a world YAML (rows, posts, slopes, a heightmap) and print its facts")
    s.add_argument("file", help="a world YAML, or the name of a shipped one (vineyard)")
    s.set_defaults(func=cmd_world)
    return p


def _cap_workers(args) -> None:
    """--workers above the machine's CPUs is cut to them, and a note says so (polibot_sim.limits.cap_workers)."""
    n = getattr(args, "workers", None)
    if isinstance(n, int) and not isinstance(n, bool):
        args.workers, note = limits.cap_workers(n)
        if note:  # on stdout, with the run's other notes (stderr holds the one error line, if any)
            print(f"polibot-sim: note: {note}", flush=True)


def _line(msg) -> str:
    """An error message on one line: a newline in a path would split it (escaped as \\n)."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(msg))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_outputs(args)
        _cap_workers(args)
        if hasattr(args, "effect"):
            args.effect = _effect_names(args.effect)
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"polibot-sim: error: {_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output that failed after all (a full disk): one line, nothing half-written
        where = f"{exc.filename}: " if exc.filename else "an output could not be written: "
        print(f"polibot-sim: error: {_line(where)}{_line(exc.strerror or exc)}", file=sys.stderr)
        return 2
    except MemoryError:  # past every limit of polibot_sim.limits: still one line
        print("polibot-sim: error: out of memory (an input too large for this machine; see polibot_sim.limits)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("polibot-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
