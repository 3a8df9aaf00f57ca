"""Plain-text tables of study results (what ``jaxtele evaluate`` and ``jaxtele demo`` print)."""

from __future__ import annotations

import json
from pathlib import Path

from jaxtele.tuning.studies import to_json_ready


def _f(v, fmt="{:.3f}") -> str:
    return "  -  " if v is None or v != v else fmt.format(v)


def _p(v) -> str:
    if v is None or v != v:
        return "  -  "
    return "<.0001" if v < 1e-4 else f"{v:.4f}"


def avateering_table(res: dict) -> str:
    lines = [f"Avateering study: {res['design']['users']} users x {res['design']['tries']} tries x "
             f"{len(res['techniques'])} techniques = {res['n']} trials "
             f"({res['timing']['seconds']:.1f} s, {res['timing']['trials_per_s']:.3g} trials/s)",
             f"{'technique':<12}{'grasp':>8}{'(users m±sd)':>16}{'release|grasp':>15}"
             f"{'(users m±sd)':>16}{'n':>7}"]
    for name, t in res["techniques"].items():
        g, r = t["grasp_rate_users"], t["release_rate_users"]
        lines.append(f"{name:<12}{_f(t['grasp_rate']):>8}{_f(g['mean'], '{:.2f}') + '±' + _f(g['sd'], '{:.2f}'):>16}"
                     f"{_f(t['release_rate']):>15}"
                     f"{_f(r['mean'], '{:.2f}') + '±' + _f(r['sd'], '{:.2f}'):>16}{t['n']:>7}")
    tests = res["tests"]
    a = tests["grasp"]["anova"]
    lines.append(f"grasp RM-ANOVA: F({a.get('df1')},{a.get('df2')}) = {_f(a.get('F'), '{:.3f}')}, "
                 f"p = {_p(a.get('p'))}"
                 + (f", Mauchly p = {_p(a['mauchly']['p'])}, GG p = {_p(a.get('p_gg'))}"
                    if "mauchly" in a else ""))
    b = tests["grasp"].get("anova_agents_only")
    if b:
        lines.append(f"  agents only: F({b.get('df1')},{b.get('df2')}) = {_f(b.get('F'), '{:.3f}')}, "
                     f"p = {_p(b.get('p'))}")
    for pt in tests["grasp"]["pairwise"]:
        if "FREE" in (pt["a"], pt["b"]):
            lines.append(f"  {pt['a']} vs {pt['b']}: t({pt['df']}) = {_f(pt['t'], '{:.3f}')}, "
                         f"p = {_p(pt['p'])} (Holm threshold {pt['threshold']:.5f}) "
                         f"{'significant' if pt['significant'] else 'n.s.'}")
    ra = tests["release"]["anova"]
    lines.append(f"release RM-ANOVA: F({ra.get('df1')},{ra.get('df2')}) = "
                 f"{_f(ra.get('F'), '{:.3f}')}, p = {_p(ra.get('p'))}")
    for pt in tests["release"]["pairwise"]:
        if "FREE" in (pt["a"], pt["b"]):
            lines.append(f"  release {pt['a']} vs {pt['b']}: t({pt['df']}) = {_f(pt['t'], '{:.3f}')}, "
                         f"p = {_p(pt['p'])} {'significant (Holm)' if pt['significant'] else 'n.s.'}")
    if "grasp_ratio_vs_free" in res:
        lines.append("  grasp rate / FREE: " + ", ".join(
            f"{k} {_f(v, '{:.2f}')}x" for k, v in res["grasp_ratio_vs_free"].items()))
    return "\n".join(lines)


def handover_table(res: dict) -> str:
    lines = [f"Handover study (R->H): {res['design']['partners']} partners x 3 postures x "
             f"{res['n'] // max(1, 3 * res['design']['partners'])} trials = {res['n']} trials "
             f"({res['timing']['seconds']:.1f} s, {res['timing']['trials_per_s']:.3g} trials/s)",
             f"overall success {res['n_success']}/{res['n']} = {_f(res['success_rate'])}; "
             f"base condition {res['base']['success']}/{res['base']['n']} = {_f(res['base']['rate'])}",
             "Table I (per posture):   " + "  ".join(
                 f"{k}: {v['success']}/{v['n']}" for k, v in res["by_posture"].items()),
             "Table II (per condition): " + "  ".join(
                 f"{k}: {v['success']}/{v['n']}" for k, v in res["by_condition"].items())]
    for k, v in res["by_condition"].items():
        if v.get("failures"):
            lines.append(f"  failures {k}: " + ", ".join(f"{c} {n}" for c, n in v["failures"].items()))
    lines.append(f"{'measure':<28}{'mean':>9}{'KW speed p':>12}{'KW trigger p':>14}")
    for mn, m in res["measures"].items():
        lines.append(f"{mn:<28}{_f(m['summary']['all']['mean']):>9}"
                     f"{_p(m['kruskal_speed'].get('p')):>12}{_p(m['kruskal_trigger'].get('p')):>14}")
    return "\n".join(lines)


def write_json(res: dict, path) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_json_ready(res), indent=1, allow_nan=False))
    return str(path)


__all__ = ["avateering_table", "handover_table", "write_json"]
