"""The diagnosis report: ranking, fitted values and the residual signatures it relies on."""
from __future__ import annotations

import base64
import html
import io
import os
from pathlib import Path

import numpy as np

from .records import DiagnosisResult


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def signatures_figure(res: DiagnosisResult, cases):
    """Residual signatures of the baseline: error against phase, speed, yaw rate and traction proxy."""
    from matplotlib.figure import Figure
    v = res.base_vals[0]
    r = v.residuals
    fig = Figure(figsize=(10, 6.5))
    axs = fig.subplots(2, 2)
    ph = np.asarray(v.phases)
    for lab, col in (("straight", "tab:blue"), ("pivot", "tab:red"), ("curve", "tab:green"), ("stopped", "0.6")):
        k = ph == lab
        if k.any():
            axs[0, 0].plot(r["t"][k], r["head_err_deg"][k], ".", ms=2, color=col, label=lab)
            axs[0, 1].plot(np.abs(r["speed"][k]), r["pos_err"][k], ".", ms=2, color=col, label=lab)
            axs[1, 0].plot(np.abs(r["yaw_rate"][k]), r["head_err_deg"][k], ".", ms=2, color=col, label=lab)
    axs[0, 0].set(xlabel="time (s)", ylabel="heading error (deg)", title="heading error by manoeuvre phase")
    axs[0, 1].set(xlabel="speed (m/s)", ylabel="position error (m)", title="position error vs speed")
    axs[1, 0].set(xlabel="|yaw rate| (rad/s)", ylabel="heading error (deg)", title="heading error vs yaw rate")
    if v.T_est is not None:
        axs[1, 1].plot(v.t_T, v.T_est - v.T_sim, lw=0.8)
        axs[1, 1].set(xlabel="time (s)", ylabel="torque residual (N m)", title="Eq. (11) torque residual (traction)")
    for a in axs.ravel():
        a.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _ps(e) -> str:
    def one(k, v):
        lo, hi = e["ci"].get(k, [float("nan")] * 2)
        return f"{k} = {v:.4g}" + (f" [{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) and np.isfinite(hi) else " (predicted)")
    return ", ".join(one(k, v) for k, v in e["params"].items())


def print_diagnosis(res: DiagnosisResult, cases, wall: float) -> None:
    """The console summary: baseline, the stepwise model, the ranking, what is unexplained, the next run."""
    base = res.baseline if isinstance(res.baseline, list) else [res.baseline]
    for c, b in zip(cases, base):
        print(f"baseline {c.name}: E {b['E']:.2f} %, E_p {b['E_p']:.2f} %, E_psi {b['E_psi_deg']:.2f} deg"
              + (f", torque {b['torque_rms_error_pct']:.1f} %" if "torque_rms_error_pct" in b else ""))
    sel = res.selected
    print(f"model found (stepwise): {' + '.join(sel) if sel else 'the nominal model (no effect beats the null)'}")
    print(f"{'rank':<5}{'effect':<24}{'metric':<22}{'improvement':>12}  {'gain / null':>12}  {'p':>8}  significant  "
          "fitted (95 % CI)")
    for i, e in enumerate(res.ranking, 1):
        print(f"{i:<5}{e['effect']:<24}{e['metric']:<22}{e['improvement'] * 100:>11.0f}%  {e['F']:>12.3g}  "
              f"{e['p_value']:>8.2g}  {'yes' if e['significant'] else 'no ':<11}  {_ps(e)}")
        print(f"     {e['evidence']}")
    for e in res.not_applicable:
        print(f"  -  {e['effect']:<24} not applicable: {e['reason']}")
    u = res.unexplained or {}
    if u.get("unexplained"):
        print(f"unexplained: {u['text']}")
    if res.next_run:
        print(f"next run: {res.next_run['text']}")
    n = res.null
    print(f"(significant: the fitted gain beats the gains the same fit makes on {n['copies']} copies of each bag "
          f"recorded from the nominal model itself (time step x {', '.join(f'{f:g}' for f in n['step_factors'])}, "
          f"re-quantised encoders, fresh sensor noise), F test at level {n['level']:g} with Bonferroni over "
          f"each step's candidates; {n['simulations']} simulations, {wall:.0f} s)")


def ranking_figure(res: DiagnosisResult):
    from matplotlib.figure import Figure
    rk = res.ranking
    fig = Figure(figsize=(8, 0.4 * max(3, len(rk)) + 1))
    ax = fig.subplots()
    names = [e["effect"] for e in rk][::-1]
    vals = [max(float(e["F"]), 1e-3) if np.isfinite(e["F"]) else 1e6 for e in rk][::-1]
    cols = ["tab:green" if e["significant"] else "0.6" for e in rk][::-1]
    ax.barh(names, vals, color=cols)
    ax.set_xscale("log")
    ax.axvline(1.0, color="k", ls=":", lw=1)
    ax.set_xlabel("fitted gain / mean gain on the nominal model's own copies (1: what noise gives)")
    ax.set_title("effects ranked (green: kept by the stepwise search, significant against the null)")
    fig.tight_layout()
    return fig


def write_diagnosis_report(out_dir: Path, res: DiagnosisResult, cases) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = {"signatures.png": signatures_figure(res, cases), "ranking.png": ranking_figure(res)}
    parts = ["<html><head><meta charset='utf-8'><title>polibot_sim diagnosis</title></head><body>",
             "<h1>Which physical effect is missing?</h1>",
             f"<p>bags: {html.escape(', '.join(c.name for c in cases))}</p><table border=1 cellpadding=4>",
             "<tr><th>rank</th><th>effect</th><th>metric</th><th>improvement</th><th>significant</th>"
             "<th>fitted (95 % CI)</th><th>evidence</th></tr>"]
    for i, e in enumerate(res.ranking, 1):
        ps = html.escape(_ps(e))
        parts.append(f"<tr><td>{i}</td><td>{e['effect']}</td><td>{e['metric']}</td>"
                     f"<td>{100 * e['improvement']:.0f} %</td><td>{'yes' if e['significant'] else 'no'}</td>"
                     f"<td>{ps}</td><td>{html.escape(e['evidence'])}</td></tr>")
    parts.append("</table>")
    for name, fig in figs.items():
        data = _png(fig)
        tmp = out_dir / (name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, out_dir / name)
        parts.append(f"<h2>{name[:-4]}</h2><img src='data:image/png;base64,{base64.b64encode(data).decode()}'>")
    parts.append("</body></html>")
    p = out_dir / "diagnosis.html"
    tmp = out_dir / "diagnosis.html.tmp"
    tmp.write_text("\n".join(parts))
    os.replace(tmp, p)
    return p
