"""One self-contained HTML page: figures (inline SVG), tables, and a browsable decision log.

No external files, fonts or scripts. A few lines of inline JavaScript filter the episode
list and, once the page has rendered, record on ``<body>`` how many figures have a
non-empty drawing (``data-figures-rendered``) and how many episode logs exist
(``data-episodes``) — which a headless browser test reads back. ``report.html#episode=KEY``
shows only that episode's log, opened.
"""

from __future__ import annotations

import html
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from causalplan.report.failures import FAILURE_CLASSES, FAILURE_COLOURS
from causalplan.report.stats import MIN_PAIRS
from causalplan.report.tables import (
    CLIPPED_NOTE,
    FEW_MARK,
    FEW_NOTE,
    TASK_ORDER,
    ci_text,
    object_order,
    p_text,
    relative_text,
)

#: Where the project's docs define the reward the report shows (the page a reader can look up).
REWARD_DOCS = "docs/design.md#paper-reward"

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2rem auto;max-width:1200px;
padding:0 1rem;color:#222;line-height:1.4;overflow-wrap:break-word}
.scroll{max-width:100%;overflow-x:auto}
h1{font-size:1.6rem}h2{margin-top:2.2rem;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6rem 0;font-size:.85rem}
th,td{border:1px solid #ccc;padding:.2rem .5rem;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{display:inline-block;margin:.5rem 1rem .5rem 0;vertical-align:top;max-width:100%}
.figscroll{max-width:100%;overflow-x:auto}figure svg{display:block}
figcaption{font-size:.8rem;color:#555;max-width:40rem}
@media (max-width:640px){body{margin:1rem auto}figure{margin:.5rem 0}
.stack table.data{border:0;width:100%}.stack table.data thead{display:none}
.stack table.data tr{display:block;border:1px solid #ccc;border-radius:4px;margin:.5rem 0;padding:.15rem .5rem}
.stack table.data td{display:block;border:0;border-bottom:1px solid #eee;padding:.2rem 0;text-align:right;overflow:hidden}
.stack table.data td:last-child{border-bottom:0}
.stack table.data td::before{content:attr(data-label);float:left;font-weight:600;text-align:left;margin-right:.8rem;
color:#444}}
details.episode{margin:.15rem 0;border:1px solid #e2e2e2;border-radius:4px;padding:.15rem .5rem}
details.episode>summary{cursor:pointer;font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.82rem}
.ok{color:#17803d}.bad{color:#b42318}.muted{color:#777}
pre{white-space:pre-wrap;background:#f7f7f7;padding:.3rem;margin:.1rem 0;font-size:.78rem;max-height:18rem;overflow:auto}
dl.info{margin:0;display:grid;grid-template-columns:max-content minmax(0,1fr);gap:0 .6rem;font-size:.8rem}
dl.info dt{font-weight:600}dl.info dd{margin:0}
.chips{display:flex;flex-wrap:wrap;gap:.15rem .3rem}.chip{font-size:.75rem;background:#f1f1f1;border-radius:3px;
padding:0 .25rem;white-space:nowrap}.chip.changed{background:#fff3c4}
body.focus>*:not(#log-section){display:none}body.focus .filters{display:none}
.filters{position:sticky;top:0;background:#fff;padding:.4rem 0;border-bottom:1px solid #eee}
.fc{font-size:.72rem;border-radius:3px;padding:0 .3rem;color:#fff;white-space:nowrap}
""" + "".join(
    f"tr.fc-{c}>td:first-child{{border-left:5px solid {FAILURE_COLOURS[c]}}}.fc.fc-{c}{{background:{FAILURE_COLOURS[c]}}}"
    for c in FAILURE_CLASSES
)

#: The legend of the decision log's step colours (the failure class of the answer each step acted on).
FAILURE_LEGEND = '<p class="muted">Step colour = the failure class of the LLM answer the step acted on: ' + " ".join(
    f'<span class="fc fc-{c}">{c}</span>' for c in FAILURE_CLASSES) + "</p>"


def _failure_of(info: Any) -> str | None:
    """The failure class in a step's log mapping (``llm.failure``), if it is a known one."""
    llm = info.get("llm") if isinstance(info, dict) else None
    value = llm.get("failure") if isinstance(llm, dict) else None
    return value if isinstance(value, str) and value in set(FAILURE_CLASSES) else None

SCRIPT = """
function cpFilter(){
  const v=id=>document.getElementById(id).value;
  const planner=v('f-planner'),object=v('f-object'),task=v('f-task'),text=v('f-text').toLowerCase();
  let shown=0;
  document.querySelectorAll('details.episode').forEach(d=>{
    const ok=(!planner||d.dataset.planner===planner)&&(!object||d.dataset.object===object)&&
      (!task||d.dataset.task===task)&&(!text||d.dataset.key.toLowerCase().includes(text));
    d.style.display=ok?'':'none'; if(ok) shown++;
  });
  document.getElementById('f-count').textContent=shown+' shown';
}
window.addEventListener('load',()=>{
  // on a narrow screen each row of a table.data is a block of "column: value" lines (the CSS's .stack)
  document.querySelectorAll('table.data').forEach(t=>{
    const titles=[...t.querySelectorAll('thead th')].map(th=>th.textContent);
    t.querySelectorAll('tbody tr').forEach(tr=>[...tr.children].forEach((td,i)=>{td.dataset.label=titles[i]||'';}));
  });
  document.body.classList.add('stack');
  let rendered=0;
  document.querySelectorAll('figure.plot svg').forEach(s=>{
    const b=s.getBoundingClientRect(); if(b.width>50&&b.height>50&&s.querySelectorAll('path,use,rect').length>5) rendered++;
  });
  document.body.dataset.figuresRendered=String(rendered);
  document.body.dataset.episodes=String(document.querySelectorAll('details.episode').length);
  cpFilter();
  // report.html#episode=KEY opens that episode's log (links can point at one decision log)
  const m=location.hash.match(/^#episode=(.+)$/);
  if(m){const key=decodeURIComponent(m[1]);
    document.querySelectorAll('details.episode').forEach(d=>{
      if(d.dataset.key===key){d.open=true;document.body.dataset.opened=key;}else{d.style.display='none';}});
    document.body.classList.add('focus');}
});
"""


def esc(x: Any) -> str:
    """Any value as HTML text (quotes escaped too: safe in attributes)."""
    return html.escape(str(x), quote=True)


def num(x: Any, spec: str = "") -> str:
    """A number formatted with ``spec``; anything else (a crafted store's text) escaped as text.

    Every value from the store goes through :func:`esc` or this, whatever its declared type:
    SQLite keeps whatever was written into an INTEGER or REAL column.
    """
    if _is_number(x):
        try:
            return esc(format(x, spec))
        except (ValueError, TypeError):
            pass
    return esc(x)


def inline_svg(path: Path, label: str = "") -> str:
    """The ``<svg>`` element of a matplotlib SVG file (XML prolog and doctype dropped); with ``label``, an
    image for assistive technology: ``role="img"``, ``aria-label`` and a ``<title>`` (its text alternative)."""
    text = path.read_text(encoding="utf-8")
    start = text.find("<svg")
    if start < 0:
        return ""
    svg = text[start:]
    end = svg.find(">")
    if not label or end < 0:
        return svg
    return f'<svg role="img" aria-label="{esc(label)}"{svg[4:end]}><title>{esc(label)}</title>{svg[end + 1:]}'


#: The smallest text of a figure on the page, in CSS px, at any screen width: a figure is drawn no
#: narrower than that allows (its box scrolls sideways on a narrow screen instead of shrinking its text).
MIN_TEXT_PX = 9.0


def figure_widths(svg: str) -> tuple[float, float]:
    """The natural width of a matplotlib SVG in CSS px, and the narrowest it may be drawn with its
    smallest text at least :data:`MIN_TEXT_PX` (its ``font-size`` in user units of the viewBox)."""
    size = re.search(r'<svg[^>]*\bwidth="([\d.]+)pt"[^>]*viewBox="[\d.\s-]*?\s([\d.]+)\s[\d.]+"', svg)
    if size is None:
        return 0.0, 0.0
    natural, box = float(size[1]) * 4 / 3, float(size[2])
    fonts = [float(f) for f in re.findall(r"font-size:\s*([\d.]+)px", svg)]
    if not fonts or box <= 0:
        return natural, 0.0
    return natural, box * MIN_TEXT_PX / min(fonts)


def figure_html(caption: str, path: Path, css_class: str = "plot") -> str:
    """A figure: the inline SVG (its caption as the text alternative) and the caption. It shrinks with the
    page down to the width that keeps its smallest text at :data:`MIN_TEXT_PX`; narrower screens scroll it
    sideways in its own box (the page itself never gets wider than the screen)."""
    ident = esc(Path(str(path)).stem)
    svg = inline_svg(path, caption)
    natural, narrowest = figure_widths(svg)
    size = ""
    if natural > 0:
        svg = svg.replace("<svg ", f'<svg style="width:100%;height:auto;min-width:{min(natural, narrowest):.0f}px" ', 1)
        size = f' style="width:min(100%, {natural:.0f}px)"'
    return (f'<figure class="{css_class}" id="{ident}"{size}><div class="figscroll">{svg}</div>'
            f"<figcaption>{esc(caption)}</figcaption></figure>")




def _cell(row: dict[str, Any], key: str) -> str:
    """One cell of a report table. Pseudo-columns: ``ci`` (the 95 % interval ``[low, high]``, † where cut,
    or why there is none), ``diff_ci`` (a comparison's bootstrap interval); ``p_value`` is marked ‡ when it
    comes from too few pairs; ``relative_improvement_pct`` says why it is missing."""
    if key == "ci":
        return f'<td class="num">{esc(ci_text(row))}</td>'
    if key == "diff_ci":
        if row.get("diff_ci_low") is None or row.get("diff_ci_high") is None:
            return f'<td class="num">{"– (too few pairs)" if "too few pairs" in str(row.get("notes")) else "–"}</td>'
        return f'<td class="num">[{num(row["diff_ci_low"], ".1f")}, {num(row["diff_ci_high"], ".1f")}]</td>'
    if key == "p_value" and _is_number(row.get(key)):
        return f'<td class="num">{esc(p_text(row))}</td>'
    if key == "relative_improvement_pct" and (row.get(key) is None or _is_number(row.get(key))):
        return f'<td class="num">{esc(relative_text(row))}</td>'
    v = row.get(key)
    if isinstance(v, float):
        return f'<td class="num">{num(v, ".1f")}</td>'
    if isinstance(v, int) and not isinstance(v, bool):
        return f'<td class="num">{num(v)}</td>'
    return f"<td>{'–' if v is None else esc(v)}</td>"


def _table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str]], ident: str = "") -> str:
    """A table in a container that scrolls sideways when it is wider than the page (on a narrow screen
    each row is a block of ``column: value`` lines instead: the page's script copies each column's title
    to its cells' ``data-label``); an interval cut to the
    possible range (``ci_clipped``) is marked † and explained under the table, a p value from too few
    pairs ‡."""
    head = "".join(f"<th>{esc(title)}</th>" for _, title in columns)
    body = []
    for r in rows:
        tds = [_cell(r, key) for key, _ in columns]
        body.append("<tr>" + "".join(tds) + "</tr>")
    notes = [CLIPPED_NOTE] if any(_cut(r, "ci_low") or _cut(r, "ci_high") for r in rows) else []
    notes += [FEW_NOTE] if any("p_value" == k for k, _ in columns) and any(FEW_MARK in p_text(r) for r in rows) else []
    note = "".join(f'<p class="muted">{esc(n)}</p>' for n in notes)
    table_id = f' id="{esc(ident)}"' if ident else ""
    return (f'<div class="scroll"><table class="data"{table_id}><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table></div>{note}")


def _cut(row: dict[str, Any], key: str) -> bool:
    """Whether the interval bound ``key`` (ci_low, ci_high) of a table row was cut to the possible range."""
    cut = row.get("ci_clipped")
    return isinstance(cut, str) and key.removeprefix("ci_") in cut.split("+")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _numbers(v: dict[str, Any], before: dict[str, Any] | None = None) -> str:
    """A numeric mapping (a belief) as compact ``name value`` chips; changed values marked."""
    chips = []
    for k, x in v.items():
        old = before.get(k) if before is not None else None
        changed = _is_number(old) and _is_number(x) and abs(float(old) - float(x)) > 1e-12  # type: ignore[arg-type]
        val = f"{num(old, '.3g')} → {num(x, '.3g')}" if changed else num(x, ".3g")
        chips.append(f'<span class="chip{" changed" if changed else ""}">{esc(k)} <b>{val}</b></span>')
    return f'<div class="chips">{"".join(chips)}</div>'


def _render_value(v: Any, depth: int = 0) -> str:
    if isinstance(v, dict):
        if not v:
            return '<span class="muted">{}</span>'
        if all(_is_number(x) for x in v.values()):
            return _numbers(v)
        if depth >= 3:
            return f"<pre>{esc(json.dumps(v, indent=1))}</pre>"
        v = dict(v)
        rows = []
        if isinstance(v.get("belief_before"), dict) and isinstance(v.get("belief_after"), dict):
            # the hybrid's belief update in one place: before → after for what changed
            before, after = v.pop("belief_before"), v.pop("belief_after")
            gone = [k for k in before if k not in after]
            note = f'<div class="muted">acted on: {esc(", ".join(gone))}</div>' if gone else ""
            rows.append(f"<dt>belief before → after</dt><dd>{_numbers(after, before)}{note}</dd>")
        rows += [f"<dt>{esc(k)}</dt><dd>{_render_value(x, depth + 1)}</dd>" for k, x in v.items()]
        return f'<dl class="info">{"".join(rows)}</dl>'
    if isinstance(v, list):
        text = json.dumps(v)
        return f"<pre>{esc(text)}</pre>" if len(text) > 60 else f"<code>{esc(text)}</code>"
    if isinstance(v, str) and (len(v) > 80 or "\n" in v):
        return f"<pre>{esc(v)}</pre>"
    if isinstance(v, float):
        return num(v, ".4g")
    return esc(v)


def _episode(e: dict[str, Any]) -> str:
    solved = e["terminal"] is True or e["terminal"] == 1
    status = '<span class="ok">solved</span>' if solved else '<span class="bad">not solved</span>'
    fault = f" fault {e['fault']}" if e["fault"] else ""
    counts = (e.get("prompt_tokens"), e.get("completion_tokens"))
    tokens = sum(counts) if all(_is_number(t) for t in counts) else " + ".join(map(str, counts))  # type: ignore[arg-type]
    summary = (
        f"{esc(e['object'])} · {esc(e['task'])}{esc(fault)} · run {num(e['run_index'])} · <b>{esc(e['planner_label'])}</b>"
        f" — reward {num(e['reward'])} ({num(e['reward_pct'], '.1f')} %), {num(e['steps'])} steps, {status}"
        + (f", {num(tokens, ',')} tokens" if tokens else "")
    )
    steps = []
    for s in e.get("trajectory") or []:
        if not isinstance(s, dict):
            s = {"action": s}
        obs = '<span class="ok">success</span>' if s.get("observation") else '<span class="bad">failure</span>'
        fc = _failure_of(s.get("info"))
        row_class = f' class="fc-{fc}"' if fc else ""
        chip = f'<br><span class="fc fc-{fc}">{fc}</span>' if fc else ""
        steps.append(
            f"<tr{row_class}><td class=num>{num(s.get('step'))}</td><td>{esc(s.get('action'))}</td>"
            f"<td>{esc(s.get('kind'))}{chip}</td>"
            f"<td>{obs}</td><td class=num>{num(s.get('reward'))}</td><td>{_render_value(s.get('info') or {})}</td></tr>"
        )
    table = (
        '<div class="scroll"><table><thead><tr><th>step</th><th>final action</th><th>kind</th><th>observation</th>'
        f"<th>reward</th><th>decision log</th></tr></thead><tbody>{''.join(steps)}</tbody></table></div>"
    )
    settings = esc(json.dumps(e.get("planner_settings")))
    meta = f'<p class="muted">seed {num(e["seed"])} · key {esc(e["episode_key"])} · settings {settings}</p>'
    return (
        f'<details class="episode" data-planner="{esc(e["planner_label"])}" data-object="{esc(e["object"])}" '
        f'data-task="{esc(e["task"])}" data-key="{esc(e["episode_key"])}"><summary>{summary}</summary>{meta}{table}</details>'
    )


def _failures_section(rows: Sequence[dict[str, Any]]) -> str:
    """The rate of each failure class per planner × LLM × object × task, with Wilson 95 % CIs."""
    if not rows:
        return ""
    group = [k for k in ("planner", "llm", "object", "task") if k in rows[0]]
    head = "".join(f"<th>{esc(k)}</th>" for k in group) + "<th>answers</th>"
    head += "".join(f'<th><span class="fc fc-{c}">{esc(c)}</span></th>' for c in FAILURE_CLASSES)
    head += "<th>steps to 1st valid</th><th>longest repeat run</th><th>tokens / useful step</th>"
    body = []
    for r in rows:
        tds = [f"<td>{esc(r.get(k))}</td>" for k in group] + [f'<td class="num">{num(r.get("answers"))}</td>']
        for c in FAILURE_CLASSES:
            rate, lo, hi = r.get(str(c)), r.get(f"{c}_low"), r.get(f"{c}_high")
            if isinstance(rate, int | float) and isinstance(lo, int | float) and isinstance(hi, int | float):
                tds.append(f'<td class="num">{num(100 * rate, ".0f")} <span class="muted">[{num(100 * lo, ".0f")}–'
                           f'{num(100 * hi, ".0f")}]</span></td>')
            else:
                tds.append("<td>–</td>")
        for k in ("steps_to_first_valid", "longest_repeat_run", "tokens_per_useful_step"):
            v = r.get(k)
            tds.append(f'<td class="num">{num(v, ".1f")}</td>' if _is_number(v) else "<td>–</td>")
        body.append("<tr>" + "".join(tds) + "</tr>")
    return (
        '<h2 id="failures">What the LLM got wrong</h2><p class="muted">Share (%) of each failure class among the '
        "answers the steps acted on, with Wilson 95 % intervals; steps to the first valid new answer and the longest "
        "run of repeats are episode means; tokens per useful step are all LLM tokens over the valid new answers.</p>"
        f'<div class="scroll"><table class="data" id="failure-table"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody>'
        "</table></div>"
    )


def _select(ident: str, label: str, values: Sequence[str]) -> str:
    opts = "".join(f'<option value="{esc(v)}">{esc(v)}</option>' for v in values)
    return f'<label>{esc(label)} <select id="{ident}" onchange="cpFilter()"><option value="">all</option>{opts}</select></label>'


def render_page(
    *,
    title: str,
    experiment: dict[str, Any],
    provenance: dict[str, Any],
    n_episodes: int,
    figures: Sequence[tuple[str, Path]],
    averages: Sequence[dict[str, Any]],
    cells: Sequence[dict[str, Any]],
    comparisons: Sequence[dict[str, Any]],
    logged: Sequence[dict[str, Any]],
    log_note: str,
    planners: Sequence[str],
    failures: Sequence[dict[str, Any]] = (),
    axes_section: str = "",
    grid_total: int | None = None,
    left_out: str = "",
) -> str:
    counted = f"{num(n_episodes)} stored episodes" if grid_total is None else f"{num(n_episodes)} of {num(grid_total)} episodes"
    if grid_total is not None and n_episodes < grid_total:  # a report built mid-run says so at the top
        counted = (f"<strong>{counted}; partial</strong> (the grid is not finished: every figure and test is of the "
                   "episodes stored so far)")
    figs = "".join(figure_html(cap, p) for cap, p in figures)
    left_out = f" <strong>{esc(left_out)}</strong>" if left_out else ""
    comp_cols = [("treatment", "treatment"), ("baseline", "baseline"), ("task", "task"), ("pairs", "pairs"),
                 ("treatment_pct", "treatment %"), ("baseline_pct", "baseline %"), ("mean_diff_pp", "Δ (pp)"),
                 ("diff_ci", "Δ 95 % CI (pp)"), ("relative_improvement_pct", "relative change"), ("wins", "wins"),
                 ("ties", "ties"), ("losses", "losses"), ("p_value", "p"), ("test", "test"), ("notes", "notes")]
    avg_cols = [("task", "task"), ("planner", "planner"), ("objects", "objects"), ("episodes", "episodes"),
                ("reward_pct", "reward %"), ("ci", "95 % CI")]
    cell_cols = [("task", "task"), ("object", "object"), ("planner", "planner"), ("episodes", "episodes"),
                 ("reward_pct", "reward %"), ("ci", "95 % CI"), ("basu_reward_pct", "Basu reward %"),
                 ("success_rate", "solved share"), ("mean_steps", "steps"),
                 ("llm_tokens_per_episode", "LLM tokens / episode")]
    objects = object_order(sorted({e["object"] for e in logged}))
    tasks = [t for t in TASK_ORDER if any(e["task"] == t for e in logged)]
    filters = (
        '<div class="filters">' + _select("f-planner", "planner", planners) + " " + _select("f-object", "object", objects)
        + " " + _select("f-task", "task", tasks)
        + ' <label>key contains <input id="f-text" oninput="cpFilter()" size="18"></label> '
        + '<span id="f-count" class="muted"></span></div>'
    )
    no_pair = "<p class='muted'>No treatment/baseline pair in this experiment.</p>"
    legend = FAILURE_LEGEND if failures else ""
    comps = _table(comparisons, comp_cols, "comparisons") if comparisons else no_pair
    prov = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in provenance.items())  # in a .scroll
    cfg = esc(json.dumps(experiment, indent=2, sort_keys=True))
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1"><style>{CSS}</style></head>
<body>
<h1>{esc(title)}</h1>
<p>{counted} · config hash <code>{esc(experiment.get("config_hash"))}</code> ·
reward = the paper's reward as % of the maximum achievable (the project's <code>{REWARD_DOCS}</code>). Built from the
results store only.{left_out}</p>
<h2 id="figures">Figures</h2>{figs}
{axes_section}
<h2 id="headline">Headline comparison (paired over matching object, task, fault and run)</h2>{comps}
<p class="muted">Δ is the mean paired difference in percentage points with a percentile-bootstrap 95 % interval
(10,000 resamples, fixed seed; given from {MIN_PAIRS} pairs on); the relative change is that of the mean over
objects, relative to the baseline's, as the paper reports it — given only over a positive baseline; p is a
two-sided Wilcoxon signed-rank test (‡: too few pairs for it to reach 0.05).</p>
<h2 id="averages">Average over objects</h2>{_table(averages, avg_cols, "averages-table")}
<p class="muted">95 % CI: the t interval of the mean over these objects from the spread of each object's episodes
(Welch–Satterthwaite degrees of freedom; the same interval as the object's own row when there is one object).
None where an object has one episode (n too small) or no object's episodes differ (no spread).</p>
<h2 id="cells">Per planner, object and task</h2>{_table(cells, cell_cols, "cells-table")}
{_failures_section(failures)}
<section id="log-section"><h2 id="log">Decision log</h2><p class="muted">{esc(log_note)}</p>{legend}{filters}
<div id="episodes">{"".join(_episode(e) for e in logged)}</div></section>
<h2 id="provenance">Provenance</h2><div class="scroll"><table>{prov}</table></div>
<details><summary>Experiment config</summary><pre>{cfg}</pre></details>
<script>{SCRIPT}</script>
</body></html>
"""
    return re.sub(r"[ \t]+\n", "\n", page)


#: The columns of the causal-model table (report of a grid with a causal-model axis).
MODEL_COLUMNS = [("task", "task"), ("object", "object"), ("planner", "planner"), ("expert", "expert %"),
                 ("crowd_participants", "participants"), ("crowd_mean", "crowd mean %"), ("crowd_se", "± SE"),
                 ("aggregate", "aggregate %"), ("ensemble", "ensemble %"), ("chatgpt", "ChatGPT %"),
                 ("llm", "LLM-made %"), ("none", "none %")]
AXIS_COLUMNS = [("task", "task"), ("planner", "planner"), ("alpha", "α"), ("beta", "β"), ("episodes", "episodes"),
                ("reward_pct", "reward %"), ("ci", "95 % CI")]


def axes_html(figures: Sequence[tuple[str, Path]], models: Sequence[dict[str, Any]], best: Sequence[dict[str, Any]],
              notes: Sequence[str]) -> str:
    """The report's section on the grid axes (causal models, α × β, evolving models); empty without axes."""
    if not figures and not models and not best:
        return ""
    figs = "".join(figure_html(cap, p, "plot axis") for cap, p in figures)
    parts = ['<section id="axes-section"><h2 id="axes">Grid axes: causal models, α and β, evolving models</h2>', figs]
    if models:
        parts.append('<h3 id="causal-models">Reward % per causal model (crowd: mean over participants ± SE)</h3>')
        with_f1 = any("llm_f1" in r for r in models)  # LLM-made models stored (F1 as 0.00-1.00, not .1f)
        parts.append(_table([{**r, "llm_f1": None if r.get("llm_f1") is None else f"{r['llm_f1']:.2f}"} for r in models]
                            if with_f1 else models, MODEL_COLUMNS + [("llm_f1", "LLM-made F1")] * with_f1))
    if best:
        parts.append('<h3 id="best-cells">Best α × β cell per task</h3>' + _table(best, AXIS_COLUMNS))
    parts += [f'<p class="muted">{esc(n)}</p>' for n in notes]
    return "".join(parts) + "</section>"



#: A table of ``rows`` under ``columns`` (key, title), for the report sections written in their own modules.
table_html = _table
