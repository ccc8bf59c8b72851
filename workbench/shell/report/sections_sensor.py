"""Report section "Your sensor": present when the scenario was written by ``workbench identify``.

The scenario's ``[provenance]`` names the recording, its kind and the rest segment;
the identification is recomputed from them (nothing is cached), and the section holds
the Allan-deviation figure, the identified table and the design card of the tuned
filters.  With a datasheet scenario the builder returns no section.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from workbench.shell.report.content import Figure, Paragraph, Section, Table

if TYPE_CHECKING:  # pragma: no cover
    from workbench.shell.report.build import ReportOptions

__all__ = ["section_sensor", "TITLE"]

TITLE = "Your sensor"


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.4g}"


def section_sensor(opts: "ReportOptions", progress) -> tuple[Section | None, list]:
    """``(Section, [])`` for an identified scenario, ``(None, [])`` otherwise."""
    from workbench.scenario import as_scenario

    sc = as_scenario(opts.scenario)
    prov = sc.get("provenance", {})
    if prov.get("source") != "identify":
        return None, []
    progress("your sensor: identification")
    from workbench.analysis.compare import compare_estimators
    from workbench.evaluation.design_card import design_card
    from workbench.shell.documents import card_rows, design_card_document
    from workbench.data import read_recording
    from workbench.evaluation.identify import identify

    s = Section(TITLE)
    seg = prov.get("segment_s") or None
    try:
        rec = read_recording(prov["recording"], kind=prov.get("kind") or "auto")
        res = identify(rec, segment=tuple(seg) if seg else None)
    except ValueError as exc:
        s.add(Paragraph(f"The scenario was identified from {prov.get('recording')!r}, which "
                        f"cannot be read again here ({exc}); the figures below are the "
                        "scenario's."))
        res = None
    if res is not None:
        s.add(Paragraph(
            f"Noise identified from {res.name} ({res.kind}), rest {res.segment_s[0]:.2f}–"
            f"{res.segment_s[1]:.2f} s ({res.duration_s:.1f} s at {res.rate_hz:.4g} Hz): "
            "overlapping Allan deviation of each axis (allantools) with its 68 % interval, "
            "and the fitted asymptotes (slopes −½ white noise, 0 bias instability, +½ random "
            "walk). PSD convention: two-sided, S = N² for a density N, so σ_A(τ) = N/√τ."))
        s.add(Figure.of(res.plot(), caption="Allan deviation of the gyros (left, °/h) "
                     "and accelerometers (right, µg) with the fitted model and 68 % band."))
        d = res.to_dict()
        rows = []
        for triad in ("gyro", "accel"):
            for k, v in d[triad].items():
                rows.append([f"{triad}.{k}", *[_fmt(x) for x in v]])
        s.add(Table(["parameter", "x", "y", "z"], rows,
                    caption="Identified figures (— : not identifiable from this segment)."))
        if res.not_identifiable:
            s.add(Paragraph("Not identifiable from this segment: "
                            + "; ".join(res.not_identifiable) + "."))
    progress("your sensor: design card")
    card = design_card_document(design_card(compare_estimators(sc, tune=True), sc))
    head, rows = card_rows(card)
    s.add(Table(head, rows, caption=(
        "Design card for this sensor: each level-1 filter at its tuned T, the predicted RMS "
        "tilt error and the share of each noise source in its variance, and F(z) (Tustin, "
        "second-order sections) at the sensor's rate.")))
    l2 = card["level2"]
    s.add(Paragraph(
        f"Level-2 cascade tuned for this sensor: T = {l2['T']:.4g} s, T2 = {l2['T2']:.4g} s, "
        f"T1 = {l2['T1']:.4g} s; RMS position {l2['rms_x_m']:.3g} m, velocity "
        f"{l2['rms_v_mps']:.3g} m/s."))
    return s, []
