"""The report of ``hierbal experiments``: what was run (the model's own TOML values), the table of
the paper's findings, each split into its checkable claims with the measured figures, per plant,
and every figure, as Markdown and JSON."""

from __future__ import annotations

import numpy as np

from hierbal_cli.base.structure import GAIN_UNITS, POSTURE_GAIN_UNITS

from ..sim import EXPERIMENTS
from .quantities import format_metric, label_of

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


def run_hierarchies(results: dict) -> list[str]:
    """The hierarchies of ``results[(experiment, hierarchy)]``, in the order they were run (the
    model's declaration order)."""
    return list(dict.fromkeys(h for _, h in results))


def findings(results: dict, labels: dict[str, str] | None = None) -> list[dict]:
    """``results[(experiment, hierarchy)] = SimResult`` → one row per experiment run for every
    hierarchy of the results, with one verdict per claim of the paper's finding. The paper's
    claims compare its three controllers: for a set of hierarchies without them, the row lists
    the measured values, ``claims_checked`` is False and ``reproduced`` None.
    ``labels``: the tables' name of each hierarchy (default its name)."""
    order = run_hierarchies(results)
    rows = []
    for name, exp in EXPERIMENTS.items():
        if not order or not all((name, h) in results for h in order):
            continue
        metrics = {h: results[(name, h)].metrics for h in order}
        vals = {h: metrics[h][exp.evaluated] for h in order}
        also = {k: {h: metrics[h][k] for h in order} for k in exp.evaluated_also}
        failed = [h for h in order if results[(name, h)].fell]
        checked = exp.check(metrics)  # empty without the hierarchies the claims compare
        unchecked = bool(exp.claims) and not checked
        claims = [
            {
                "claim": c.text,
                "metric": c.metric,
                "rule": c.rule,
                "holds": ok,
                "values": {h: metrics[h][c.metric] for h in order},
            }
            for c, ok in checked
        ]
        rows.append(
            {
                "experiment": name,
                "figure": exp.figure,
                "paper_setting": exp.paper_setting,
                "description": results[(name, order[0])].description,
                "finding": exp.finding,
                "evaluated": exp.evaluated,
                "hierarchies": order,
                "labels": {h: (labels or {}).get(h, h) for h in order},
                "values": vals,
                "also": also,
                "claims": claims,
                "claims_checked": not unchecked,
                "reproduced": None if unchecked else all(c["holds"] for c in claims) and not failed,
                "counts": {h: results[(name, h)].counts for h in order},
            }
        )
    return rows


def markdown(rows: list[dict], header: str = "") -> str:
    """The findings table of the experiments report, in Markdown: a column per hierarchy run."""
    lines = [header] if header else []
    if not rows:
        return "\n".join(lines) + "\n"
    order, labels = rows[0]["hierarchies"], rows[0]["labels"]
    lines += [
        "| experiment | the paper's claim | metric | rule | "
        + " | ".join(labels[h] for h in order)
        + " | holds |",
        "| --- | --- | --- | --- | " + "--- | " * len(order) + "--- |",
    ]
    for r in rows:
        exp = f"{r['experiment']} ({r['figure']}, {r['paper_setting']})"
        if not r["claims_checked"]:
            v = r["values"]
            lines.append(
                f"| {exp} | not checked: the claims compare the paper's three controllers | "
                f"{r['evaluated']} |  | "
                + " | ".join(_fmt(r["evaluated"], v[h]) for h in order)
                + " | - |"
            )
        for k, c in enumerate(r["claims"]):
            v = c["values"]
            lines.append(
                f"| {exp if k == 0 else ''} | {c['claim']} | {c['metric']} | {c['rule']} | "
                + " | ".join(_fmt(c["metric"], v[h]) for h in order)
                + f" | {'yes' if c['holds'] else 'NO'} |"
            )
        shown = {c["metric"] for c in r["claims"]} | (
            set() if r["claims_checked"] else {r["evaluated"]}
        )
        for k, vals in r["also"].items():
            if k not in shown:
                lines.append(
                    f"|  | (also) | {k} |  | "
                    + " | ".join(_fmt(k, vals[h]) for h in order)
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
            values = ", ".join(_fmt(r["evaluated"], v[h]) for h in r["hierarchies"])
            if not r["claims_checked"]:
                cells.append(f"not checked ({values})")
            else:
                cells.append(f"{held}/{len(r['claims'])} claims ({values})")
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


def _task_text(t) -> str:
    """A task's gains (eq. 7) with their units, and its spring saturation."""
    units = POSTURE_GAIN_UNITS if t.type == "posture" else GAIN_UNITS
    text = ", ".join(f"{k} = {_values(t.gains[k], units[k])}" for k in t.kind.gains if k in t.gains)
    if t.frames:
        text = f"{', '.join(t.frames)}: " + text
    return text + (f", saturation at {t.e_max:g} m" if t.kind.saturates and t.e_max else "")


def _contact_text(c) -> str:
    """A contact's model (eqs. 12-15) with its units."""
    text = f"{c.frame}, {c.type}: f_min = {c.f_min:g} N, f_max = {c.f_max:g} N, μ = {c.mu:g}"
    if c.type == "surface6d":
        text += f", CoP x in [{c.cop_x[0]:g}, {c.cop_x[1]:g}] m, y in [{c.cop_y[0]:g}, {c.cop_y[1]:g}] m"
    else:
        text += f", normal ({', '.join(f'{x:g}' for x in c.normal)})"
    return text + f", Q = {_values(c.Q, '')}"


def _hierarchy_text(h) -> str:
    """A hierarchy's levels below the contacts, projection and soft constraints (Sec. II-E)."""
    levels = " > ".join("+".join(lvl) for lvl in h.levels)
    return (
        f"{h.label or h.name}: contacts > {levels}"
        + ("" if h.projected else " (not projected, Sec. II-F)")
        + "; given up in the order "
        + ", ".join(h.relax_order)
        + "; weights "
        + ", ".join(f"{w:g}" for w in h.relax_weights)
        + f"; the ladder protects {h.protect}"
    )


def model_table(robot) -> str:
    """The values of the model's TOML that decide the results, with their sections: the
    amplitudes, every task's gains, every contact's model, every hierarchy."""
    cfg, st = robot.config, robot.structure
    amps = ", ".join(
        f"{k} = {v:g} {AMPLITUDE_UNITS.get(k, '')}".rstrip()
        + (" (scaled from the robot)" if k in cfg.experiments_scaled else "")
        for k, v in cfg.experiments.items()
    )
    rows = [("[experiments] amplitudes", amps or "none")]
    rows += [(f"[[tasks]] {t.name} ({t.type})", _task_text(t)) for t in st.tasks]
    rows.append(("[joints] armature", _values(cfg.armature, "kg m²")))
    rows += [(f"[[contacts]] {c.name}", _contact_text(c)) for c in st.contacts]
    rows += [(f"[hierarchies.{h.name}]", _hierarchy_text(h)) for h in st.hierarchies]
    rows.append(("[joints] locked", ", ".join(cfg.locked) or "none"))
    return (
        "| "
        + cfg.toml_path.name
        + " | value |\n| --- | --- |\n"
        + "".join(f"| {k} | {v} |\n" for k, v in rows)
    )


def report_header(
    robot, plants: list[str], backend: str, options: dict, hierarchies: list[str] | None = None
) -> str:
    """What the runs were: model, plants, QP backend, plant options, the controllers
    (``hierarchies``, default all the model's), and the model TOML's values (amplitudes, gains,
    contact model, hierarchies) as a table."""
    hierarchies = hierarchies or list(robot.structure.hierarchy_names)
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
        + ", ".join(f"{label_of(robot, h)} ({h})" for h in hierarchies)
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
    labels = {h.name: label_of(robot, h.name) for h in robot.structure.hierarchies}
    rows = {pl: findings(campaign.results[pl], labels) for pl in plants}
    run = [h for pl in plants for h in run_hierarchies(campaign.results[pl])]
    text = report_header(robot, plants, backend, options, list(dict.fromkeys(run)) or None)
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
    labels = {h.name: label_of(robot, h.name) for h in robot.structure.hierarchies}
    rows = {pl: findings(campaign.results[pl], labels) for pl in plants}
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
