"""A summary as text: a line a grid point for the terminal, and ``report.md``, the table a
paper prints (each share and mean with its 95 % interval, the grid points compared on the same
draws)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from postcrash.batch.report import percent, point_label

# The shares and the means a table shows, in order: the summary's intervals key, the heading.
SHARES = (("recovered_fraction", "recovered [%]"),
          ("peak_within_lane", "peak deviation within a lane [%]"),
          ("followed_by_secondary_impact_fraction", "followed by a secondary impact [%]"))
MEANS = (("time_to_recovery_s_median", "time to recovery, median [s]"),
         ("peak_lateral_deviation_m_median", "peak lateral deviation, median [m]"),
         ("peak_lateral_deviation_m_mean", "peak lateral deviation, mean [m]"),
         ("vehicles_involved_mean", "vehicles involved, mean"),
         ("expected_mais3_occupants_mean", "expected MAIS 3+ occupants, mean"))
PAIRED = (("recovered", "recovered [pp]"),
          ("followed_by_secondary_impact", "secondary impact [pp]"),
          ("vehicles_involved", "vehicles involved"),
          ("expected_mais3_occupants", "expected MAIS 3+ occupants"),
          ("peak_lateral_deviation_m", "peak lateral deviation [m]"))


def decimals(value: float) -> int:
    """The decimals that give ``value`` three significant digits (at most 4; 0 from 100)."""
    if value == 0 or not math.isfinite(value):
        return 2
    return min(4, max(0, 2 - math.floor(math.log10(abs(value)))))


def number(value: float, digits: int) -> str:
    """``value`` to ``digits`` decimals, with a true minus sign (none on a zero)."""
    text = f"{value:.{digits}f}"
    return text.lstrip("-") if float(text) == 0 else text.replace("-", "−")


def interval(ci: list[float] | None, scale: float = 1.0, digits: int = 1) -> str:
    if ci is None:
        return "-"
    low, high = (scale * v for v in ci)
    return f"{number(low, digits)} to {number(high, digits)}"


def p_value(p: float | None) -> str:
    """Two significant digits (1.0, 0.12, 0.0070), below 0.001 as such."""
    if p is None:
        return "-"
    if p < 0.001:
        return "<0.001"
    return f"{p:#.2g}".rstrip(".")


def share_cell(entry: Mapping, runs: int) -> str:
    """A share in per cent with its interval, its n where it is not the row's ``runs``."""
    if not entry["n"]:
        return "-"
    n = f" [n = {entry['n']}]" if entry["n"] != runs else ""
    return f"{percent(entry['k'], entry['n'])} ({interval(entry['ci95'], 100.0, 1)}){n}"


def mean_cell(entry: Mapping) -> str:
    if entry["estimate"] is None:
        return "-"
    digits = decimals(entry["estimate"])
    return f"{number(entry['estimate'], digits)} ({interval(entry['ci95'], 1.0, digits)})"


def difference_cell(entry: Mapping, share: bool) -> str:
    if entry["difference"] is None:
        return "-"
    if share:
        d = 100.0 * entry["difference"]
        return f"{d:+.1f} ({interval(entry['ci95'], 100.0, 1)})".replace("-", "−")
    digits = decimals(entry["difference"])
    sign = "+" if entry["difference"] >= 0 else ""
    return (f"{sign}{number(entry['difference'], digits)} "
            f"({interval(entry['ci95'], 1.0, digits)})")


def group_lines(result: dict) -> list[str]:
    """One line a grid point of a summary, for a terminal; where every point is a single run,
    one line a point of the other keys, pooled over the key of most values; then a line a
    paired comparison."""
    lines, groups = [], result.get("groups", [])
    if "pooled" in result:
        lines.append(f"single runs, pooled over {result['pooled']['over']}:")
        groups = result["pooled"]["groups"]
    elif groups and all(g["runs"] <= 1 for g in groups):
        return lines  # one key, a run a value: the total line says it all
    for group in groups:
        lines.append(_group_line(group))
    for c in result.get("paired", []):
        text = (f"{point_label(c['b'])} − {point_label(c['a'])}, {c['pairs']} pairs: "
                f"recovered {_said(c['recovered'], ' pp')}")
        if "followed_by_secondary_impact" in c:
            text += (f"; secondary impact {_said(c['followed_by_secondary_impact'], ' pp')}"
                     f"; expected MAIS 3+ occupants {_said(c['expected_mais3_occupants'])}")
        lines.append(text)
    return lines


def _said(entry: Mapping, unit: str = "") -> str:
    """A paired difference for the terminal: its value, interval and McNemar's p."""
    cell = difference_cell(entry, bool(unit))
    if cell == "-":
        return cell
    value, ci = cell.split(" (", 1)
    text = f"{value}{unit} (95 % CI {ci}"
    return text + (f", McNemar p {p_value(entry['mcnemar_p'])}" if unit else "")


def _group_line(group: dict) -> str:
    done, p50 = group["finished"], group["time_to_recovery_s"]["p50"]
    # The share, its count and its interval of the same runs: those whose recovery is known
    # (a window too short to show the hold is neither), as report.md gives them.
    share = group["intervals"]["recovered_fraction"]
    k, n, ci = share["k"], share["n"], share["ci95"]
    known = "" if n == done else " known"
    text = f"{point_label(group['point'])}: recovered " + (
        f"{percent(k, n)} % ({k} of {n}{known}"
        + (f"; 95 % CI {interval(ci, 100.0, 1)} %)" if ci else ")") if n else "-")
    text += ", median time to recovery " + (f"{p50:.1f} s" if p50 is not None else "-")
    within = group["peak_within"]
    if within["lane"] is not None:
        text += (f"; peak deviation within half a lane {100 * within['half_lane']:.1f} %, a "
                 f"lane {100 * within['lane']:.1f} %, the road {100 * within['road']:.1f} %")
    if group["errors"]:
        text += f", {group['errors']} error" + ("s" if group["errors"] > 1 else "")
    if "oracle" in group:
        o, share = group["oracle"], group["oracle"]["recovered_of_recoverable"]
        gap = o["peak_minus_oracle_m"]["p50"]
        text += (f"; of {o['recoverable']} recoverable impacts (oracle) recovered "
                 + (f"{share:.1%}" if share is not None else "-")
                 + ", peak deviation above the oracle's: median "
                 + (f"{gap:.2f} m" if gap is not None else "-"))
    return text


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(head: list[str], rows: list[list[str]], numeric_from: int) -> list[str]:
    rule = ["---" if i < numeric_from else "--:" for i in range(len(head))]
    return [_row(head), _row(rule), *(_row(r) for r in rows)]


def report_markdown(result: dict, title: str) -> str:
    """``report.md``: a grid point a row, each share and mean with its 95 % interval; then
    each two grid points that differ in one key, compared on the same draws."""
    m = result["interval_methods"]
    groups = result.get("groups") or [{"point": {}, **result}]
    keys = list(groups[0]["point"]) or ["runs"]
    present = groups[0]["intervals"]
    shares = [(k, h) for k, h in SHARES if k in present]
    means = [(k, h) for k, h in MEANS if k in present]
    lines = [f"# {title}: each answer with its 95 % interval", "",
             f"{result['runs']} runs, {result['finished']} finished. Shares with the "
             f"{m['share']} interval, means and medians with the {m['mean_median']} "
             f"(seed {m['seed']}); n: the finished runs.", "", "## By grid point", ""]
    rows = [[*(str(g["point"].get(k, "all")) for k in keys), str(g["finished"]),
             *(share_cell(g["intervals"][k], g["finished"]) for k, _ in shares),
             *(mean_cell(g["intervals"][k]) for k, _ in means)] for g in groups]
    lines += _table([*keys, "n", *(h for _, h in shares), *(h for _, h in means)], rows,
                    len(keys))
    if "impacts_on_wrecks" in groups[0]:
        lines += ["", "## Impacts on standing wrecks", "",
                  "Every impact on a wreck at rest, and those by a vehicle that had it ahead in "
                  "a lane the wreck covers for 2 s or more before it.", ""]
        rows = [[*(str(g["point"].get(k, "all")) for k in keys), str(g["impacts_on_wrecks"]),
                 str(g["impacts_on_wrecks_in_sight_2s"])] for g in groups]
        lines += _table([*keys, "impacts on wrecks", "of them in sight ≥ 2 s"], rows,
                        len(keys))
    comparisons = result.get("paired", [])
    if comparisons:
        measured = [(k, h) for k, h in PAIRED if k in comparisons[0]]
        lines += ["", "## Paired, on the same draws (b − a)", "",
                  f"Two grid points that differ in one key, run by run on the same draws; n: "
                  f"the pairs where both runs finished (recovered: where both are known). "
                  f"Shares in percentage points with {m['paired_share']}; means with the "
                  f"{m['paired_mean']}.", ""]
        head = ["a", "b", "n"]
        for k, h in measured:
            head += [h, "McNemar p"] if k in ("recovered", "followed_by_secondary_impact") \
                else [h]
        rows = []
        for c in comparisons:
            row = [_short(c["a"], c["varies"]), _short(c["b"], c["varies"]), str(c["pairs"])]
            for k, _ in measured:
                share = "mcnemar_p" in c[k]
                n = f" [n = {c[k]['n']}]" if c[k]["n"] != c["pairs"] else ""
                row.append(difference_cell(c[k], share) + n)
                if share:
                    row.append(p_value(c[k]["mcnemar_p"]))
            rows.append(row)
        lines += _table(head, rows, 2)
    return "\n".join(lines) + "\n"


def _short(point: Mapping, varies: str) -> str:
    """A point by the key its comparison varies, the others after it."""
    rest = ", ".join(f"{k}={v}" for k, v in point.items() if k != varies)
    return f"{point[varies]}" + (f" ({rest})" if rest else "")
