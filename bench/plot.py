"""The speed-vs-error plot of `voxcast-bench`: one panel per scene, warm frame time against RMSE (log-log),
one line per setting (pre-integration / jitter / samples_per_pixel) through the sample distances, and the
service's DEFAULT setting marked with a star (matplotlib, the `bench` extra)."""

from __future__ import annotations

import math
from pathlib import Path

from server.core.error_estimate import meets_aim


def config_label(r: dict) -> str:
    if r["mode"] != "composite":
        return f"spp {r['spp']}"
    pre = "pre-int" if r["preintegration"] else "trapezoid"
    jit = "jitter" if r["jitter"] else "no jitter"
    return f"{pre}, {jit}, spp {r['spp']}"


def plot(rows: list[dict], path: Path, meta: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    cols = min(3, len(scenes))
    nrows = math.ceil(len(scenes) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 4.2 * nrows), dpi=100, squeeze=False)
    labels = list(dict.fromkeys(config_label(r) for r in rows))
    styles = {lab: (plt.cm.tab10(i % 10), "o-" if "spp 1" in lab else "s--") for i, lab in enumerate(labels)}
    for ax, name in zip(axes.flat, scenes):
        mine = [r for r in rows if r["scene"] == name]
        for lab in dict.fromkeys(config_label(r) for r in mine):
            pts = sorted(((r["sample_distance_voxels"], r["ms_median"], max(r["rmse"], 1e-9)) for r in mine
                          if config_label(r) == lab), reverse=True)  # coarse to fine, not by noisy time
            ds, xs, ys = zip(*pts)
            colour, style = styles[lab]
            ax.plot(xs, ys, style, color=colour, label=lab, markersize=4)
            for d, x, y in pts:
                ax.annotate(f"{d:g}", (x, y), textcoords="offset points", xytext=(3, 3), fontsize=6,
                            color=colour)
        for r in mine:
            if r.get("default"):
                ax.plot([r["ms_median"]], [max(r["rmse"], 1e-9)], marker="*", markersize=17, color="gold",
                        markeredgecolor="black", zorder=5, linestyle="none")
                ax.annotate("default", (r["ms_median"], max(r["rmse"], 1e-9)), textcoords="offset points",
                            xytext=(8, -12), fontsize=8, fontweight="bold")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("warm GL frame, median (ms)", fontsize=8)
        ax.set_ylabel("RMSE vs converged reference", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
    spare = list(axes.flat)[len(scenes):]
    for ax in spare:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=styles[lab][0], linestyle="-" if "spp 1" in lab else "--",
                          marker="o" if "spp 1" in lab else "s", label=lab) for lab in labels]
    handles.append(plt.Line2D([], [], marker="*", color="gold", markeredgecolor="black", markersize=13,
                              linestyle="none", label="service default"))
    if spare:  # the legend fills the first empty panel
        spare[0].legend(handles=handles, loc="center", fontsize=9, title="setting (composite: TF, jitter)")
        bottom = 0.0
    else:
        fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=8)
        bottom = 0.09
    fig.suptitle(f"voxcast speed vs error - {meta['device']}, {meta['size']}x{meta['size']} px; "
                 "point labels: sample_distance in voxels (smallest spacing)", fontsize=10)
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    fig.savefig(path)
    plt.close(fig)


def estimate_table(rows: list[dict]) -> str:
    """The error estimate (`estimate_error`) beside the true error, for the rows that have one: the
    companion's step, its frame time, estimate / true and whether the contract's aim holds (within 2x, or
    both below 1e-4), for the RMSE and the max."""
    out = ["| scene | d (voxels) | companion d | companion ms | true RMSE | estimate | ratio | aim "
           "| true max | estimate | ratio | aim |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | :---: | ---: | ---: | ---: | :---: |"]
    for r in rows:
        if "estimate_rmse" not in r:
            continue
        cells = [r["scene"], f"{r['sample_distance_voxels']:g}"]
        ratio = r.get("estimate_ratio")
        cells += [f"{r['sample_distance_voxels'] / ratio:.3g}" if ratio else "-",
                  f"{r['estimate_ms']:.0f}" if "estimate_ms" in r else "-"]
        for est, true in ((r["estimate_rmse"], r["rmse"]), (r["estimate_max"], r["max_abs"])):
            cells += [f"{true:.2e}", f"{est:.2e}", f"{est / true:.2f}" if true > 0 else "-",
                      "yes" if meets_aim(est, true) else "**no**"]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def markdown_table(rows: list[dict]) -> str:
    """The results as Markdown tables (docs/accuracy.md): every row, the default rows in bold; then the
    error estimate beside the true error."""
    flag = {None: "-", True: "on", False: "off"}
    out = ["| scene | d (voxels) | pre-int | jitter | spp | ms (median) | RMSE | max abs |",
           "| --- | ---: | :---: | :---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        cells = [r["scene"], f"{r['sample_distance_voxels']:g}", flag[r.get("preintegration")],
                 flag[r.get("jitter")], str(r["spp"]), f"{r['ms_median']:.1f}", f"{r['rmse']:.2e}",
                 f"{r['max_abs']:.2e}"]
        if r.get("default"):
            cells = [f"**{c}**" for c in cells]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n\n" + estimate_table(rows)
