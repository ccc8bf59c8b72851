"""``fleet.html``: one self-contained page (inline CSS, inline SVG, a few lines of inline JS).

The flights that need a look (with the reasons), the files the replay refused (with
its message), a sortable table of every file and the distributions over the flights
(:meth:`workbench.tools.fleet.FleetResult.plot`).
"""

from __future__ import annotations

import html
import re
from pathlib import Path

__all__ = ["render_fleet_html", "COLUMNS"]

#: (entry key, header, format) of the table's columns.
COLUMNS = (
    ("path", "file", None), ("kind", "kind", None), ("status", "status", None),
    ("duration_s", "duration s", ".1f"), ("rate_hz", "IMU Hz", ".1f"),
    ("reference", "reference", None), ("default_estimator", "default estimator", None),
    ("rms_inclination_deg", "RMS °", ".3f"), ("best_peer", "best peer", None),
    ("best_peer_rms_inclination_deg", "best peer RMS °", ".3f"),
    ("vibration_accel_rms_mps2", "accel disturbance RMS m/s²", ".2f"),
    ("vibration_hf_rms_mps2", "vibration RMS m/s²", ".2f"),
    ("clipped_samples", "clipped samples", "d"), ("gnss_delay_s", "GNSS delay s", ".3f"),
    ("rest_s", "rest s", ".1f"), ("gyro_noise_density_dps_rthz", "gyro °/s/√Hz", ".3g"),
    ("accel_noise_density_ug_rthz", "accel µg/√Hz", ".3g"), ("flags", "flags / message", None),
)

_CSS = """body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 1.5rem;
 color: #222; line-height: 1.4; }
h1 { font-size: 1.5rem; margin-bottom: .2rem; } h2 { font-size: 1.15rem; margin-top: 1.8rem;
 border-bottom: 1px solid #ccc; }
.sub { color: #555; margin-top: 0; }
table { border-collapse: collapse; font-size: .8rem; margin: .6rem 0; }
th, td { border: 1px solid #bbb; padding: .2rem .4rem; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } table.sortable th { cursor: pointer; user-select: none; }
table.sortable th:after { content: " \\2195"; color: #999; }
.wrap { overflow-x: auto; } #fleet td { white-space: nowrap; }
#fleet td.msg { white-space: normal; min-width: 24rem; max-width: 34rem; font-size: .75rem; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.error td { background: #fde8e8; } tr.skipped td { color: #777; }
tr.flagged td { background: #fff5d6; }
figure { margin: .8rem 0; } figure svg { max-width: 100%; height: auto; }
figcaption, .note { font-size: .8rem; color: #555; }"""

_JS = """document.querySelectorAll("table.sortable").forEach(function (t) {
  t.querySelectorAll("th").forEach(function (th, c) {
    th.addEventListener("click", function () {
      var asc = th.dataset.dir !== "asc"; th.dataset.dir = asc ? "asc" : "desc";
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[c].dataset.v, y = b.cells[c].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        var r = (x === "" || y === "") ? (x === "") - (y === "")
              : (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
        return asc ? r : -r;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});"""


def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _cell(entry: dict, key: str, fmt: str | None) -> str:
    v = entry.get(key)
    if key == "path":
        return f'<td data-v="{_e(v)}" title="{_e(v)}">{_e(Path(v).name)}</td>'
    if key == "flags":
        text = entry.get("error") or entry.get("reason") or "; ".join(v or [])
        return f'<td class="msg" data-v="{_e(text)}">{_e(text)}</td>'
    if fmt is None or v is None:
        return f'<td data-v="{_e(v)}">{"—" if v is None else _e(v)}</td>'
    return f'<td class="num" data-v="{v!r}">{format(v, fmt)}</td>'


def _svg(svg: bytes) -> str:
    text = svg.decode("utf-8")
    text = re.sub(r"^<\?xml[^>]*>\s*", "", text)
    return re.sub(r"<!DOCTYPE[^>]*>\s*", "", text)


def render_fleet_html(doc: dict, figure_svg: bytes) -> bytes:
    """The page of a ``fleet --json`` document ``doc`` with the distributions figure
    ``figure_svg`` (SVG bytes) inlined."""
    files, s = doc["files"], doc["summary"]
    lim = s["limits"]
    out = ['<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">',
           f"<title>Fleet: {s['files']} files</title><style>{_CSS}</style></head><body>",
           f"<h1>Fleet: {s['ok']} flights replayed</h1>",
           f'<p class="sub">{s["files"]} files: {s["ok"]} replayed, {s["errors"]} refused by '
           f'the replay, {s["skipped"]} not recordings; {s["flagged"]} flagged. '
           f'{s["computed"]} computed, {s["cached"]} from the cache, in {s["wall_s"]:.1f} s '
           + (f"on the Dask scheduler {_e(s['scheduler'])}" if s["scheduler"]
              else f"on {s['workers']} local process(es)") + ".</p>"]
    flagged = [e for e in files if e["flags"]]
    out.append(f"<h2>Flights that need a look ({len(flagged)})</h2>")
    if flagged:
        out.append("<table><thead><tr><th>file</th><th>reasons</th></tr></thead><tbody>")
        out += [f'<tr><td title="{_e(e["path"])}">{_e(Path(e["path"]).name)}</td>'
                f'<td>{"<br>".join(_e(r) for r in e["flags"])}</td></tr>' for e in flagged]
        out.append("</tbody></table>")
    else:
        out.append("<p>None.</p>")
    band = (s.get("settings") or {}).get("vibration_band_hz", 10.0)
    out.append(f'<p class="note">Flagged when the accelerometer disturbance across gravity '
               f'(specific force minus gravity, as <code>spectrum</code> computes it) has an RMS '
               f'above {lim["vibration_hf_rms_mps2"]:g} m/s² in the vibration band (above '
               f'{band:g} Hz), when the log flags clipped samples or '
               f'readings sit at a full-scale range, when |GNSS delay| exceeds '
               f'{lim["gnss_delay_s"]:g} s, or when the default estimator\'s inclination RMS '
               f'exceeds {lim["worse_ratio"]:g}× the best peer\'s and by more than '
               f'{lim["worse_min_deg"]:g}°.</p>')
    errors = [e for e in files if e["status"] == "error"]
    if errors:
        out.append(f"<h2>Refused by the replay ({len(errors)})</h2><table><thead><tr>"
                   "<th>file</th><th>message (as <code>workbench replay</code> prints it)</th>"
                   "</tr></thead><tbody>")
        out += [f'<tr class="error"><td title="{_e(e["path"])}">{_e(Path(e["path"]).name)}'
                f'</td><td>{_e(e["error"])}</td></tr>' for e in errors]
        out.append("</tbody></table>")
    out.append("<h2>Every file</h2><p class=\"note\">Click a column header to sort. RMS: "
               "inclination error against the log's reference; noise densities: mean over "
               "the identified axes of the longest rest (two-sided PSD, S = N²).</p>")
    out.append('<div class="wrap"><table class="sortable" id="fleet"><thead><tr>'
               + "".join(f"<th>{_e(h)}</th>" for _, h, _ in COLUMNS) + "</tr></thead><tbody>")
    for e in files:
        cls = "flagged" if e["flags"] else e["status"] if e["status"] != "ok" else ""
        out.append(f'<tr class="{cls}">' + "".join(_cell(e, k, f) for k, _, f in COLUMNS)
                   + "</tr>")
    out.append("</tbody></table></div>")
    out.append("<h2>Distributions over the flights</h2><figure>" + _svg(figure_svg)
               + "<figcaption>Identified gyro and accelerometer noise densities (flights with "
               "a rest of at least 10 s), and the default estimator's inclination RMS over the "
               "best peer's (1: as good; dashed: the flag limit). Log scales; a tick per "
               "flight.</figcaption></figure>")
    out.append(f"<script>{_JS}</script></body></html>\n")
    return "\n".join(out).encode("utf-8")
