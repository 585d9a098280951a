"""Terminal tables shared by ``hil sim``, ``hil run`` and ``hil report``."""

from __future__ import annotations

from rich.table import Table


def _s(v: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def detection_table(summary: dict) -> Table:
    """Who was attacked, who was flagged and when, events, then the spread and the claims."""
    t = Table(title=f"{summary['scenario']} ({summary['mode']}, seed {summary['seed']}, "
              f"{summary['duration_s']:g} s, detector {summary['detector']['form']})",
              header_style="bold")
    for col in ("agent", "attacked", "armed at s", "onset s", "flagged at s", "delay s",
                "false alarms",
                "events", "min IET ms", "MIET bound ms", "max |ua-uahat|"):
        t.add_column(col, justify="right")
    for a in summary["agents"]:
        t.add_row(str(a["id"]), "yes" if a["attacked"] else "no", _s(a["armed_at_s"]),
                  _s(a["attack_onset_s"]),
                  _s(a["detected_at_s"]) if a["attacked"] else (
                      _s(a["alarms"][0][0]) if a["alarms"] else "-"),
                  _s(a["detection_delay_s"]),
                  str(a["false_alarms"]), str(a["events"]),
                  _s(a["min_inter_event_s"] and a["min_inter_event_s"] * 1e3, "{:.1f}"),
                  _s(a["miet_bound_s"] and a["miet_bound_s"] * 1e3, "{:.3f}"),
                  _s(a["max_estimation_error"], "{:.2f}"))
    sp = summary["output_spread"]
    parts = [f"{k.replace('_attack', '')} {v['max']:.3g}" for k, v in sp.items()
             if v and k != "initial"]
    t.caption = ("output spread max: " + ", ".join(parts) + "\nclaims: " + ", ".join(
        f"{c['id']} {'yes' if c['holds'] else 'NO'}" for c in summary["claims"]))
    return t
