"""Sphinx directives that generate cadc's reference pages from the code and the measurements.

- ``cadc-keys`` (argument ``scenario`` or ``campaign``): every key of every table of the file,
  from :mod:`cadc.schema` (the pydantic models' Field descriptions): type, unit, default,
  allowed values, description. Nothing is listed by hand.
- ``cadc-builtins`` (argument ``scenarios`` or ``campaigns``): the built-in files with their
  one-line descriptions.
- ``cadc-bench``: the tables of ``docs/bench.json`` (written by ``cadc bench --json``).
- ``cadc-cli``: the command line, from the typer app.

Each builds docutils nodes directly, so no text from a docstring is re-parsed as markup.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, ClassVar

from docutils import nodes
from docutils.parsers.rst import Directive, directives

_DOCS = Path(__file__).resolve().parents[1]
_SELF_REF = re.compile(r"\s*\((?:see )?docs/[\w/.-]+\.md\)")


def _cell(content: str | nodes.Node, literal: bool = False) -> nodes.entry:
    entry = nodes.entry()
    para = nodes.paragraph()
    if isinstance(content, nodes.Node):
        para += content
    elif content:
        para += nodes.literal(text=content) if literal else nodes.Text(content)
    entry += para
    return entry


def _table(
    headers: list[str], rows: list[list[Any]], widths: list[int], literal: set[int] | None = None
) -> nodes.table:
    literal = literal or set()
    table = nodes.table(classes=["cadc-generated"])
    group = nodes.tgroup(cols=len(headers))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    row = nodes.row()
    for h in headers:
        row += _cell(h)
    head += row
    group += head
    body = nodes.tbody()
    for cells in rows:
        row = nodes.row()
        for i, c in enumerate(cells):
            row += _cell(c, literal=i in literal and isinstance(c, str))
        body += row
    group += body
    return table


def _clean(text: str) -> str:
    return _SELF_REF.sub("", text).replace("``", "").replace("`", "")


class KeysDirective(Directive):
    """Every key of a scenario or campaign file, table by table."""

    required_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        from cadc.schema import campaign_tables, crane_scenario_tables, scenario_tables

        which = self.arguments[0]
        makers = {
            "scenario": scenario_tables,
            "crane": crane_scenario_tables,
            "campaign": campaign_tables,
        }
        if which not in makers:
            raise self.error(f"cadc-keys: expected one of {sorted(makers)}, got {which!r}")
        tables = makers[which]()
        out: list[nodes.Node] = []
        for t in tables:
            title = t.header or f"top level of a {which} file".replace(
                "crane file", "crane scenario file"
            )
            section_id = nodes.make_id(f"{which}-keys-{t.title}")
            rubric = nodes.rubric(text=title, ids=[section_id])
            out.append(rubric)
            if t.summary:
                out.append(nodes.paragraph(text=_clean(t.summary)))
            rows = [
                [k.name, k.type, k.unit, k.default, k.allowed, _clean(k.description)]
                for k in t.keys
            ]
            if rows:
                headers = ["key", "type", "unit", "default", "allowed", "description"]
                out.append(_table(headers, rows, [14, 10, 8, 12, 12, 44], literal={0, 3}))
        return out


class BuiltinsDirective(Directive):
    """The built-in scenarios or campaigns, a line each."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        which = self.arguments[0]
        if which == "scenarios":
            from cadc.scenario import builtin_scenarios

            items = builtin_scenarios()
        elif which == "campaigns":
            from cadc.campaign import builtin_campaigns

            items = dict(builtin_campaigns())
        else:
            raise self.error(f"cadc-builtins: expected scenarios or campaigns, got {which!r}")
        rows = [[name, str(desc)] for name, desc in sorted(items.items())]
        return [_table(["name", "what it flies"], rows, [20, 80], literal={0})]


def _us(v: float) -> str:
    return f"{v:.3g} µs" if v < 1000 else f"{v / 1000:.3g} ms"


class BenchDirective(Directive):
    """The tables of docs/bench.json: re-plan times per QP backend, steps, closed loop."""

    option_spec: ClassVar[dict[str, Any]] = {"file": directives.unchanged}

    def run(self) -> list[nodes.Node]:
        path = _DOCS / self.options.get("file", "bench.json")
        env = self.state.document.settings.env
        env.note_dependency(str(path))
        data = json.loads(path.read_text(encoding="utf-8"))
        out: list[nodes.Node] = []
        m = data.get("machine", {})
        out.append(
            nodes.paragraph(
                text=f"Machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, Python "
                f"{m.get('python', '?')}, numpy {m.get('numpy', '?')}"
                + (" (quick run)" if data.get("quick") else "")
                + "."
            )
        )
        for key, title in (
            ("mpc_replan_us", "MPC re-plan, the paper's configuration (paper-step20)"),
            ("mpc_replan_default_us", "MPC re-plan, cadc's default configuration"),
        ):
            block = data.get(key) or {}
            if not block:
                continue
            out.append(nodes.rubric(text=title))
            daqp = block.get("daqp", {}).get("median")
            rows = []
            for name, r in sorted(block.items(), key=lambda kv: kv[1].get("median", 0)):
                ratio = f"{r['median'] / daqp:.1f}" if daqp else ""
                rows.append(
                    [
                        name,
                        _us(r["median"]),
                        _us(r["p99"]),
                        str(r.get("n", "")),
                        ratio,
                        f"{r.get('max_plan_difference_m', 0.0):.1e}",
                    ]
                )
            out.append(
                _table(
                    ["backend", "median", "p99", "re-plans", "÷ DAQP", "plan vs DAQP [m]"],
                    rows,
                    [18, 14, 14, 10, 10, 16],
                    literal={0},
                )
            )
        own = (data.get("mpc_replan_us") or {}).get("daqp", {})
        if "daqp_solve" in own:
            out.append(nodes.rubric(text="The DAQP re-plan: DAQP's own solve and the rest"))
            rows = [
                ["whole re-plan", _us(own["median"]), _us(own["p99"])],
                ["DAQP's solve (its own clock)", _us(own["daqp_solve"]["median"]),
                 _us(own["daqp_solve"]["p99"])],
                ["the rest (vectors, DAQP's update, plan, Python)",
                 _us(own["overhead"]["median"]), _us(own["overhead"]["p99"])],
            ]  # fmt: skip
            out.append(_table(["part", "median", "p99"], rows, [50, 25, 25]))
        paths = data.get("replan_paths_us")
        if paths:
            out.append(nodes.rubric(text="A re-plan as flown: in the compiled loop and embedded"))
            rows = [
                ["in the compiled loop (paper-square)", _us(paths["in_loop"]["median"]),
                 _us(paths["in_loop"]["p99"])],
                ["a Controller.update that re-plans", _us(paths["controller_update"]["median"]),
                 _us(paths["controller_update"]["p99"])],
            ]  # fmt: skip
            out.append(_table(["re-plan", "median", "p99"], rows, [50, 25, 25]))
        step = data.get("inner_step_us")
        if step:
            out.append(
                nodes.rubric(text="One inner-loop step (plan, flatness, observer, law, RK4)")
            )
            rows = [["compiled", _us(step["median"]), _us(step["p99"]), str(step.get("n", ""))]]
            py = step.get("python")
            if py:
                rows.append(["Python blocks", _us(py["median"]), _us(py["p99"]), str(py["n"])])
            out.append(_table(["engine", "median", "p99", "samples"], rows, [20, 20, 20, 20]))
        loop = data.get("closed_loop")
        if loop:
            out.append(nodes.rubric(text="Closed loop"))
            rows = [
                [
                    loop["scenario"],
                    f"{loop['duration_s']:g} s",
                    f"{loop['realtime_factor']:.0f}×",
                    f"{loop.get('realtime_factor_including_setup', float('nan')):.0f}×",
                ]
            ]
            out.append(
                _table(
                    ["scenario", "flight", "real-time factor", "including setup"],
                    rows,
                    [25, 25, 25, 25],
                )
            )
        scaling = data.get("scaling")
        if scaling:
            out.append(nodes.rubric(text="Scaling of the DAQP re-plan"))
            rows = [
                [str(s["control_points"]), str(s["variables"]), str(s["constraint_rows"]),
                 _us(s["median_us"]), _us(s["p99_us"])]
                for s in scaling
            ]  # fmt: skip
            out.append(
                _table(
                    ["control points per output", "variables", "rows", "median", "p99"],
                    rows,
                    [20, 20, 20, 20, 20],
                )
            )
        nmpc = data.get("nmpc_ipopt_replan_us")
        if nmpc:
            out.append(nodes.rubric(text="NMPC peer: CasADi multiple shooting + IPOPT"))
            rows = [
                ["solve time median / p99", f"{_us(nmpc['median'])} / {_us(nmpc['p99'])}"],
                ["position RMSE, NMPC / cadc", f"{nmpc['position_rmse_m']:.2f} / "
                 f"{nmpc['cadc_position_rmse_m']:.2f} m"],
                ["largest pitch, NMPC", f"{nmpc['max_pitch_deg']:.1f}°"],
            ]  # fmt: skip
            out.append(_table(["what", "value"], rows, [50, 50]))
        return out


def _paragraphs(text: str) -> list[nodes.Node]:
    out: list[nodes.Node] = []
    for block in (text or "").replace("\b", "").split("\n\n"):
        block = " ".join(block.split())
        if block:
            out.append(nodes.paragraph(text=block))
    return out


class CliDirective(Directive):
    """Every subcommand of ``cadc`` with its usage, arguments and options, read from the typer
    app through its click command (typer builds on its own copy of click)."""

    def run(self) -> list[nodes.Node]:
        import typer.main

        from cadc.cli import app

        group = typer.main.get_command(app)
        ctx_type = type(group.make_context("cadc", [], resilient_parsing=True))
        root = ctx_type(group, info_name="cadc")
        out: list[nodes.Node] = [*_paragraphs(group.help or "")]
        for name, command in sorted(group.commands.items()):
            if getattr(command, "hidden", False):
                continue
            ctx = ctx_type(command, info_name=name, parent=root)
            out.append(nodes.rubric(text=f"cadc {name}", ids=[nodes.make_id(f"cadc-{name}")]))
            out += _paragraphs(command.help or "")
            usage = command.get_usage(ctx).removeprefix("Usage: ")
            out.append(nodes.literal_block(text=usage, language="text"))
            rows = []
            for param in command.params:
                record = param.get_help_record(ctx)
                if record is None:  # an argument
                    help_text = getattr(param, "help", None) or ""
                    rows.append([param.human_readable_name, help_text])
                else:
                    rows.append([record[0], " ".join(record[1].split())])
            if rows:
                out.append(_table(["argument or option", "what it does"], rows, [35, 65], {0}))
        return out


_SECTIONS = {"Parameters", "Returns", "Attributes", "Yields", "Raises", "Other Parameters"}
_DASH = re.compile(r"^(\s*)(\S.*?)\s+\u2014\s+(.*)$")


def one_line_entries(lines: list[str]) -> list[str]:
    """cadc's one-line numpy entries, ``name : type \u2014 what it is``, as napoleon reads them:
    the description on its own indented line (continuation lines at the entry's indentation,
    as some Returns entries write them, are indented too).

    Parameters
    ----------
    lines : list of str
        A docstring's lines.
    """
    out: list[str] = []
    section = None
    base = None
    in_entry = False
    for i, line in enumerate(lines):
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() in _SECTIONS and nxt.strip() and set(nxt.strip()) == {"-"}:
            section, base, in_entry = line.strip(), None, False
            out.append(line)
            continue
        if section is None or not line.strip() or set(line.strip()) == {"-"}:
            if not line.strip():
                in_entry = False
                if section is not None and out and out[-1].strip() == "":
                    section = None  # a blank line after a blank: the section is over
            out.append(line)
            continue
        indent = len(line) - len(line.lstrip())
        if base is None:
            base = indent
        if indent < base:
            section = None
            out.append(line)
            continue
        m = _DASH.match(line)
        if indent == base and m:
            out.append(m.group(1) + m.group(2))
            out.append(m.group(1) + "    " + m.group(3))
            in_entry = True
        elif indent == base and in_entry and " : " not in line and section == "Returns":
            out.append(" " * (base + 4) + line.strip())
        else:
            if indent == base:  # an entry without a dash: its description follows, indented
                in_entry = False
            out.append(line)
    return out


def _process_docstring(
    app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    lines[:] = one_line_entries(lines)


def setup(app: Any) -> dict[str, Any]:
    # before napoleon (priority 500) turns the numpy sections into fields
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)
    app.add_directive("cadc-keys", KeysDirective)
    app.add_directive("cadc-builtins", BuiltinsDirective)
    app.add_directive("cadc-bench", BenchDirective)
    app.add_directive("cadc-cli", CliDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
