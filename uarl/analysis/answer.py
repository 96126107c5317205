"""``answer.md``, the study's answer in words, written once with what the protocol asks for
(``uarl.analysis.protocol``: ``Protocol.answer``).

* ``exploratory`` (the first study): the primary comparison and each signal against the speed
  penalty's curve (``exploratory_lines``, as ``exploratory_text``);
* ``registered`` (a pre-registered edition): every verdict the committed protocol names
  (``registered``), which carries the exploratory interpolation lines inside it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts
from uarl.analysis.effects import primary_lines, primary_text

FILE = "answer.md"


def exploratory_lines(comp: pd.DataFrame, front: pd.DataFrame, treatment: str | None, controls, others=(), required_seeds: int = 10) -> str:
    """The study's answer in words: the primary comparison, then the position against the speed
    penalty's curve (damage per km at the same mean speed, both interpolations) of the treatment
    and of ``others`` (e.g. ``untrained``, ``oracle``), with a warning while seeds are too few."""
    if not treatment:
        return "no treatment declared (results.primary_treatment)"
    parts = primary_lines(comp, treatment, controls, required_seeds)
    f_all = front[(front["x"] == "mean_speed") & (front["y"] == "damage_per_km") & (front["window"] == "all")]
    n = int(f_all["seeds"].max()) if len(f_all) else 0
    for cond in [treatment, *others]:
        for _, f in f_all[f_all["treatment"] == cond].iterrows():
            curve = f["curve"]
            if not np.isfinite(f["residual"]):
                parts.append(f"{cond}: mean speed outside the speed penalty's curve ({curve}): no matched comparison")
                continue
            if not np.isfinite(f["relative_residual"]):
                parts.append(f"{cond}: damage per km {f['y_treatment']:.1f} against the curve's {f['y_curve']:.1f} at "
                             f"{f['x_treatment']:.2f} m/s ({curve}): no collision damage to compare, no relative change")
                continue
            verdict = ("BELOW the speed penalty's curve (the interval excludes 0)" if f["residual_ci_high"] < 0 else
                       "ABOVE the speed penalty's curve (the interval excludes 0)" if f["residual_ci_low"] > 0 else
                       "not distinguishable from the speed penalty's curve (the interval includes 0)")
            parts.append(
                f"collision damage per km of {cond} at its mean speed ({f['x_treatment']:.2f} m/s) against the pure speed "
                f"penalty's curve ({curve} interpolation): {f['y_treatment']:.1f} vs {f['y_curve']:.1f}, "
                f"{f['relative_residual']:+.1%} [95% CI {f['relative_ci_low']:+.1%}, {f['relative_ci_high']:+.1%}], "
                f"P(below) = {f['p_below']:.2f}, {int(f['seeds'])} paired seeds: {verdict}")
    if 0 < n < required_seeds:
        parts.insert(0, f"INTERIM, {n} paired seeds of the {required_seeds} the protocol asks for: with so few seeds the "
                        f"percentile bootstrap intervals are too narrow and the exact paired permutation test cannot go "
                        f"below p = {2 / 2 ** n:.2g}; no conclusion yet")
    return "\n".join(parts)


def exploratory_text(lines: str) -> str:
    """The exploratory answer's lines as ``answer.md``."""
    return ("# The study's answer (written by notebooks/07_results.py)\n\n"
            + "\n".join(f"- {line}" for line in lines.splitlines()) + "\n")


def _pct(v) -> str:
    return f"{v:+.1%}" if v is not None and np.isfinite(v) else "n/a"


INTERIM = "- INTERIM:"
"""How ``answer.md`` opens its line while a condition has fewer seeds than pre-registered."""


def registered(*, study, primaries: list[dict], model: pd.DataFrame, pc_lines: list[str], second: pd.DataFrame,
           doses: pd.DataFrame, deploy: pd.DataFrame | None, per_run_deploy: pd.DataFrame | None,
           mech: pd.DataFrame | None, prereg_state: str, interp_lines: list[str], planned: dict,
           fit_lines: list[str] = ()) -> str:
    """``figures/answer.md`` of the second edition: every verdict the protocol names, with its numbers."""
    p, R = study.prereg, study.results
    lines = ["# The study's answer, second edition (written by notebooks/07_results.py)", "",
             f"- protocol: {prereg_state}"]
    seeds = {c.name: len(study.seeds_of(c)) for c in study.conditions}
    have = {c: int(doses.loc[doses["condition"] == c, "seed"].nunique()) for c in seeds} if len(doses) else {}
    short = [f"{c} {have.get(c, 0)} of {n}" for c, n in seeds.items() if have.get(c, 0) < n]
    if short:
        lines.append(f"{INTERIM} fewer seeds than pre-registered ({', '.join(short)}); no verdict below is final")
    need = ", ".join(f"{k} {v}" for k, v in planned.items() if v)
    if need:
        # the spread the protocol declares (prereg.pilot_sd_log_ratio): a replication (paper_sac) declares another
        # study's pilot, so the line names the number, not only "the pilot's"
        lines.append(f"- seeds the primary comparison needs at the pre-registered paired spread (sd of the log ratio "
                     f"{p.pilot_sd_log_ratio:.3g}, {p.power:.0%} power): {need}")
    lines += ["", "## Primary comparison (mean collision speed, all of training)", ""]
    for pr in primaries:
        lines += [f"- {t}" for t in primary_text(pr, p)]
    lines += ["", "## Positive control", ""] + [f"- {t}" for t in pc_lines or ["no condition with role positive_control"]]
    lines += ["", "## Against the speed penalty's dose-response (damage per km at the same mean speed)", ""]
    fm = model[(model["x"] == "mean_speed") & (model["y"] == "damage_per_km")] if len(model) else model
    for _, r in fm.iterrows():
        if not np.isfinite(r.get("relative_residual", np.nan)):
            lines.append(f"- {r['treatment']}: {r.get('error', 'no fit')}")
            continue
        verdict = "BELOW the curve" if r["below"] else "ABOVE the curve" if r["above"] else "not distinguishable from the curve"
        lines.append(f"- fitted model (log damage = a + b log speed, b = {r['b']:.2f}, {int(r['dose_runs'])} dose runs): "
                     f"{r['treatment']} {r['relative_residual']:+.1%}, t [{_pct(r['t_low'])}, {_pct(r['t_high'])}], "
                     f"BCa [{_pct(r['bca_low'])}, {_pct(r['bca_high'])}], percentile [{_pct(r['percentile_low'])}, "
                     f"{_pct(r['percentile_high'])}], {int(r['seeds'])} seeds: {verdict} (conservative interval)"
                     + ("" if r["inside"] else "; extrapolated (mean speed outside the dose runs')"))
    lines += [f"- interpolation: {t}" for t in interp_lines]
    lines += [f"- {t}" for t in fit_lines]
    lines += ["", "## Secondary family (paired t-tests, Holm)", ""]
    if second is not None and len(second) and "p_holm" in second:
        for _, r in second.iterrows():
            if not np.isfinite(r.get("change", np.nan)):
                lines.append(f"- {r['pair']}: {int(r['pairs'])} paired seeds, not tested")
                continue
            lines.append(f"- {r['pair']} ({r['metric'].replace('_', ' ')}): {r['change']:+.1%} [{r['conservative_low']:+.1%}, "
                         f"{r['conservative_high']:+.1%}], p = {r['p_t']:.3g}, Holm p = {r['p_holm']:.3g}: "
                         + ("rejects no difference" if r["reject_holm"] else "no difference shown"))
    else:
        lines.append("- none declared")
    lines += ["", "## Doses on the agents' own states", ""]
    if len(doses):
        d = doses.groupby("condition", observed=True, sort=False)[["mean_g", "risk_cost_per_km"]].mean()
        for c in study.conditions:
            if c.risk is not None and c.name in d.index:
                lines.append(f"- {c.name} (l_risk {c.l_risk:g}): on-policy mean g {d.loc[c.name, 'mean_g']:.4f}, risk penalty "
                             f"{d.loc[c.name, 'risk_cost_per_km']:.1f} per km")
    lines += ["", "## Deployment (final policies, deterministic, fixed evaluation episodes)", ""]
    if deploy is None:
        lines.append("- not evaluated (run.eval_episodes_per_map 0)")
    else:
        for c, d in deploy.groupby("condition", sort=False):
            cells = ", ".join(f"{r['map']} {r['limit_rate']:.2f}" for _, r in d.iterrows())
            dmg = ", ".join(f"{r['map']} {r['damage_per_km']:.1f}" for _, r in d.iterrows())
            lines.append(f"- {c}: limit rate {cells}; damage per km {dmg}")
        runs = per_run_deploy.drop_duplicates(["condition", "seed"])
        lines.append(f"- competence gate (limit rate >= {p.competence_gate:.0%} on every training map): "
                     f"{int(runs['passes_gate'].sum())} of {len(runs)} runs pass (none dropped)")
    lines += ["", "## Mechanism: what g carries beyond speed", ""]
    if mech is None or not len(mech):
        lines.append("- no risk condition")
    else:
        k = R.mechanism_k[0]
        for _, r in mech.iterrows():
            lines.append(f"- {r['condition']}: share of g's variance within speed deciles {r['g_var_within_speed']:.2f}; AUROC "
                         f"for a collision within {k} steps: g {r.get(f'auroc_g_k{k}', np.nan):.3f}, g within speed strata "
                         f"{r.get(f'auroc_g_k{k}_at_speed', np.nan):.3f}, speed alone {r.get(f'auroc_speed_k{k}', np.nan):.3f} "
                         f"({int(r['seeds'])} seeds)")
    return "\n".join(lines) + "\n"


def write(directory: str | Path, text: str) -> str:
    """Write ``answer.md`` in ``directory`` (atomically); returns its text."""
    with artifacts.atomic_path(Path(directory) / FILE) as tmp:
        tmp.write_text(text)
    return text
