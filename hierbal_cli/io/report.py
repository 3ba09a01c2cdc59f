"""The report of ``hierbal experiments``: what was run (the model's own TOML values), the table of
the paper's findings, each split into its checkable claims with the measured figures, per plant,
and every figure, as Markdown and JSON."""

from __future__ import annotations

import numpy as np

from ..control import HIERARCHIES
from ..sim import EXPERIMENTS
from .quantities import format_metric, label_of

HIERARCHY_ORDER = tuple(HIERARCHIES)
#: Units of the amplitudes of a model TOML's ``[experiments]``.
AMPLITUDE_UNITS = {
    "com_step": "m",
    "com_rotation_deg": "deg",
    "hand_step": "m",
    "hand_sine": "m",
    "hand_load": "kg",
}


def _fmt(key: str, val: float) -> str:
    return format_metric(key, val)


def findings(results: dict) -> list[dict]:
    """``results[(experiment, hierarchy)] = SimResult`` → one row per experiment, with one verdict
    per claim of the paper's finding."""
    rows = []
    for name, exp in EXPERIMENTS.items():
        if not all((name, h) in results for h in HIERARCHY_ORDER):
            continue
        metrics = {h: results[(name, h)].metrics for h in HIERARCHY_ORDER}
        vals = {h: metrics[h][exp.evaluated] for h in HIERARCHY_ORDER}
        also = {k: {h: metrics[h][k] for h in HIERARCHY_ORDER} for k in exp.evaluated_also}
        failed = [h for h in HIERARCHY_ORDER if results[(name, h)].fell]
        claims = [
            {
                "claim": c.text,
                "metric": c.metric,
                "rule": c.rule,
                "holds": ok,
                "values": {h: metrics[h][c.metric] for h in HIERARCHY_ORDER},
            }
            for c, ok in exp.check(metrics)
        ]
        rows.append(
            {
                "experiment": name,
                "figure": exp.figure,
                "paper_setting": exp.paper_setting,
                "description": results[(name, HIERARCHY_ORDER[0])].description,
                "finding": exp.finding,
                "evaluated": exp.evaluated,
                "values": vals,
                "also": also,
                "claims": claims,
                "reproduced": all(c["holds"] for c in claims) and not failed,
                "counts": {h: results[(name, h)].counts for h in HIERARCHY_ORDER},
            }
        )
    return rows


def markdown(rows: list[dict], header: str = "") -> str:
    """The findings table of the experiments report, in Markdown."""
    lines = [header] if header else []
    lines += [
        "| experiment | the paper's claim | metric | rule | "
        + " | ".join(label_of(h) for h in HIERARCHY_ORDER)
        + " | holds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        for k, c in enumerate(r["claims"]):
            v = c["values"]
            exp = f"{r['experiment']} ({r['figure']}, {r['paper_setting']})" if k == 0 else ""
            lines.append(
                f"| {exp} | {c['claim']} | {c['metric']} | {c['rule']} | "
                + " | ".join(_fmt(c["metric"], v[h]) for h in HIERARCHY_ORDER)
                + f" | {'yes' if c['holds'] else 'NO'} |"
            )
        shown = {c["metric"] for c in r["claims"]}
        for k, vals in r["also"].items():
            if k not in shown:
                lines.append(
                    f"|  | (also) | {k} |  | "
                    + " | ".join(_fmt(k, vals[h]) for h in HIERARCHY_ORDER)
                    + " |  |"
                )
    return "\n".join(lines) + "\n"


def comparison(rows_by_plant: dict[str, list[dict]], plants: list[str]) -> str:
    """Side-by-side table: is each finding reproduced on each plant."""
    lines = [
        "## Findings by plant",
        "",
        "| experiment | " + " | ".join(plants) + " |",
        "| --- |" + " --- |" * len(plants),
    ]
    by = {pl: {r["experiment"]: r for r in rows_by_plant[pl]} for pl in plants}
    for name in EXPERIMENTS:
        cells = []
        for pl in plants:
            r = by[pl].get(name)
            if r is None:
                cells.append("-")
                continue
            v = r["values"]
            held = sum(c["holds"] for c in r["claims"])
            cells.append(
                f"{held}/{len(r['claims'])} claims ("
                + ", ".join(_fmt(r["evaluated"], v[h]) for h in HIERARCHY_ORDER)
                + ")"
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _values(v, unit: str) -> str:
    """One number if all entries are equal, else the list (or the range of a long one)."""
    a = np.atleast_1d(np.asarray(v, dtype=float))
    if a.size and np.all(a == a[0]):
        return f"{a[0]:g} {unit}".rstrip()
    if a.size > 6:
        return f"{a.min():g} to {a.max():g} {unit} per joint".rstrip()
    return "(" + ", ".join(f"{x:g}" for x in a) + f") {unit}".rstrip()


def _cartesian(g) -> str:
    text = (
        f"K = {_values(g.K, 'N/m')}, D = {_values(g.D, 'Ns/m')}, L = {_values(g.L, 'Nm/rad')}, "
        f"B = {_values(g.B, 'Nms/rad')}"
    )
    return text + (f", saturation at {g.e_max:g} m" if getattr(g, "e_max", 0.0) else "")


def model_table(robot) -> str:
    """The values of the model's TOML that decide the results, with their sections."""
    cfg = robot.config
    c = cfg.contact
    amps = ", ".join(
        f"{k} = {v:g} {AMPLITUDE_UNITS.get(k, '')}".rstrip()
        + (" (scaled from the robot)" if k in cfg.experiments_scaled else "")
        for k, v in cfg.experiments.items()
    )
    rows = [
        ("[experiments] amplitudes", amps or "none"),
        ("[gains.hands]", _cartesian(cfg.hand_gains)),
        ("[gains.com] (CoM frame)", _cartesian(cfg.com_gains)),
        (
            "[gains.posture]",
            f"K = {_values(cfg.K_pose, 'Nm/rad')}, D = {_values(cfg.D_pose, 'Nms/rad')}",
        ),
        ("[joints] armature", _values(cfg.armature, "kg m²")),
        (
            "[contact]",
            f"f_min = {c.f_min:g} N, μ = {c.mu:g}, CoP x in [{c.px[0]:g}, {c.px[1]:g}] m, "
            f"y in [{c.py[0]:g}, {c.py[1]:g}] m, Q = {_values(c.Q, '')}",
        ),
        (
            "[qp] soft constraints",
            "given up in the order "
            + ", ".join(cfg.relax_order)
            + "; weights "
            + ", ".join(f"{w:g}" for w in cfg.relax_weights),
        ),
        ("[joints] locked", ", ".join(cfg.locked) or "none"),
    ]
    return (
        "| "
        + cfg.toml_path.name
        + " | value |\n| --- | --- |\n"
        + "".join(f"| {k} | {v} |\n" for k, v in rows)
    )


def report_header(robot, plants: list[str], backend: str, options: dict) -> str:
    """What the runs were: model, plants, QP backend, plant options, and the model TOML's values
    (amplitudes, gains, contact model, soft constraints) as a table."""
    cfg = robot.config
    desc = cfg.raw.get("model", {}).get("description", "") if isinstance(cfg.raw, dict) else ""
    return (
        f"# hierbal experiments: {robot.name}, {' and '.join(plants)} plant, {backend} QP\n\n"
        f"Model {robot.name} from {cfg.toml_path.name}"
        + (f" ({desc})" if desc else "")
        + f": {cfg.urdf_path.name}, {robot.n} actuated joints (nq = {robot.nq}, nv = {robot.nv}), "
        f"{robot.mass:.1f} kg. Plant options: viscous friction {options['viscous_friction']} Nms/rad, "
        f"Coulomb friction {options['coulomb_friction']} Nm, mass scale {options['mass_scale']}; "
        f"duration scale {options['duration_scale']}. Controllers: "
        + ", ".join(f"{label_of(h)} ({h})" for h in HIERARCHY_ORDER)
        + ".\n\n"
        + model_table(robot)
    )


def figures_markdown(figures: dict[str, str]) -> str:
    """``experiment → file``: embedded (PNG, SVG) or linked (PDF), in the experiments' order."""
    out = []
    for name in EXPERIMENTS:
        f = figures.get(name)
        if f is None:
            continue
        exp = EXPERIMENTS[name]
        if f.endswith(".pdf"):
            out.append(f"- [{name} ({exp.figure})]({f})")
        else:
            out.append(f"**{name}** ({exp.figure})\n\n![{name}: {exp.figure}]({f})")
    return "\n\n".join(out) + "\n" if out else ""


def _figures_by_plant(plants: list[str], figures: dict[tuple[str, str], str] | None) -> dict:
    return {pl: {e: f for (p, e), f in (figures or {}).items() if p == pl} for pl in plants}


def report_text(
    robot, campaign, backend: str, options: dict, figures: dict[tuple[str, str], str] | None = None
) -> str:
    """The Markdown report of a :class:`~hierbal_cli.sim.campaign.Campaign`: the header, the
    findings per plant, the plants side by side, the failed runs. ``figures[(plant,
    experiment)]``: the file name of each figure beside the report, embedded (or linked) under
    its plant."""
    plants = campaign.plants
    rows = {pl: findings(campaign.results[pl]) for pl in plants}
    text = report_header(robot, plants, backend, options)
    by_plant = _figures_by_plant(plants, figures)
    for pl in plants:
        text += "\n" + markdown(rows[pl], f"## {pl} plant\n")
        if by_plant[pl]:
            text += f"\n### Figures, {pl} plant\n\n" + figures_markdown(by_plant[pl])
    if len(plants) > 1:
        text += "\n" + comparison(rows, plants)
    if campaign.failures:
        text += "\n## Failed runs\n\n" + "\n".join(f"- {f}" for f in campaign.failures) + "\n"
    return text


def report_json(
    robot, campaign, backend: str, options: dict, figures: dict[tuple[str, str], str] | None = None
) -> dict:
    """The JSON report: the findings per plant, the failed runs, the figures and every run's
    summary."""
    plants = campaign.plants
    by_plant = _figures_by_plant(plants, figures)
    rows = {pl: findings(campaign.results[pl]) for pl in plants}
    return {
        "model": robot.name,
        "plants": plants,
        "backend": backend,
        "options": options,
        "findings": rows[plants[0]],
        "findings_by_plant": rows,
        "failures": campaign.failures,
        "figures": by_plant,
        "runs": [r.summary() for pl in plants for r in campaign.results[pl].values()],
    }
