"""Figures for the report: matplotlib (Agg), one function per kind of plot, PNG out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lab.palette import EXPRESSION_COLOURS  # noqa: E402
from protocol.vocabulary import EXPRESSIONS  # noqa: E402
DPI = 110


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _time_axis(n: int, fps: float | None):
    if fps:
        return np.arange(n) / fps, "time (s)"
    return np.arange(n), "frame"


def probabilities(ax, p: np.ndarray, fps: float | None = None, title: str = "", shade: Sequence[int] = (),
                  style: str = "-", label_suffix: str = "", legend: bool = True, alpha: float = 1.0) -> None:
    t, xlabel = _time_axis(len(p), fps)
    for i, e in enumerate(EXPRESSIONS):
        ax.plot(t, p[:, i], style, color=EXPRESSION_COLOURS[e], label=f"{e}{label_suffix}", lw=1.6, alpha=alpha)
    for f in shade:
        x0 = f / fps if fps else f - 0.5
        ax.axvspan(x0 - (0.5 / fps if fps else 0), x0 + (0.5 / fps if fps else 1.0), color="0.8", zorder=0)
    ax.axhline(1 / 6, color="0.5", lw=0.8, ls=":")
    ax.set_ylim(0, 1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("P(expression)")
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(fontsize=7, ncol=3, loc="upper left")


def clip_probabilities(path: Path, p: np.ndarray, fps: float, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(9, 3.6))
    probabilities(ax, p, fps, title)
    return _save(fig, path)


def clip_grid(path: Path, clips: Mapping[str, tuple[np.ndarray, float]], title: str) -> Path:
    n = len(clips)
    cols = 3 if n > 4 else max(1, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 2.9 * rows), squeeze=False)
    for ax, (name, (p, fps)) in zip(axes.ravel(), clips.items()):
        probabilities(ax, p, fps, name, legend=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=6, bbox_to_anchor=(0.5, 1.0), fontsize=9)
    fig.suptitle(title, y=1.03)
    fig.tight_layout()
    return _save(fig, path)


def fap_curves(ax, series: Mapping[str, np.ndarray], highlight: Sequence[str], title: str, ylabel: str,
               fps: float | None = None) -> None:
    """Many FAP curves: the highlighted ones coloured with markers and labelled, the rest thin grey."""
    n = len(next(iter(series.values())))
    t, xlabel = _time_axis(n, fps)
    for name, y in series.items():
        if name not in highlight:
            ax.plot(t, y, color="0.75", lw=0.8, zorder=1)
    cmap = plt.get_cmap("tab10")
    markers = "os^vD<>px*"
    for i, name in enumerate(h for h in highlight if h in series):
        ax.plot(t, series[name], color=cmap(i % 10), marker=markers[i % len(markers)], markevery=max(1, n // 12),
                ms=4, lw=1.4, label=name, zorder=2)
    ax.plot([], [], color="0.75", lw=0.8, label="other FAPs")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def ideal_and_faps(path: Path, p: np.ndarray, series: Mapping[str, np.ndarray], highlight: Sequence[str],
                   title: str, ylabel: str) -> Path:
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6.4), sharex=True)
    probabilities(a, p, None, "received distribution P(expression)")
    a.set_xlabel("")
    fap_curves(b, series, highlight, title, ylabel)
    fig.tight_layout()
    return _save(fig, path)


def six_fap_panels(path: Path, panels: Mapping[str, tuple[Mapping[str, np.ndarray], Sequence[str]]],
                   title: str, ylabel: str) -> Path:
    fig, axes = plt.subplots(2, 3, figsize=(18, 7.5), squeeze=False)
    for ax, (name, (series, highlight)) in zip(axes.ravel(), panels.items()):
        fap_curves(ax, series, highlight, name, ylabel)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def overlay(path: Path, a: np.ndarray, b: np.ndarray, labels: tuple[str, str], fps: float | None, title: str,
            shade: Sequence[int] = (), only: Sequence[str] | None = None) -> Path:
    """Two probability runs in one axis: solid (a) and dashed (b)."""
    fig, ax = plt.subplots(figsize=(9, 3.8))
    t, xlabel = _time_axis(len(a), fps)
    idx = [EXPRESSIONS.index(e) for e in (only or EXPRESSIONS)]
    for f in shade:
        ax.axvspan(t[f] - (0.5 / fps if fps else 0.5), t[f] + (0.5 / fps if fps else 0.5), color="0.85", zorder=0)
    for i in idx:
        e = EXPRESSIONS[i]
        ax.plot(t, a[:, i], "-", color=EXPRESSION_COLOURS[e], lw=1.8, label=f"{e}: {labels[0]}")
        ax.plot(t, b[:, i], "--", color=EXPRESSION_COLOURS[e], lw=1.6, label=f"{e}: {labels[1]}")
    ax.axhline(1 / 6, color="0.5", lw=0.8, ls=":")
    ax.set_ylim(0, 1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("P(expression)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2 if len(idx) > 1 else 1, loc="upper left")
    return _save(fig, path)


def confusion(path: Path, matrix: np.ndarray, labels: Sequence[str], title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 5))
    rows = matrix.sum(axis=1, keepdims=True)
    frac = np.divide(matrix, rows, out=np.zeros_like(matrix, dtype=float), where=rows > 0)
    im = ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for i in range(matrix.shape[0]):
        for j in range(matrix.shape[1]):
            ax.text(j, i, f"{int(matrix[i, j])}", ha="center", va="center",
                    color="white" if frac[i, j] > 0.6 else "black", fontsize=9)
    ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true (posed label)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="fraction of the row")
    return _save(fig, path)


def rate_vs_fidelity(path: Path, points: Sequence[tuple[str, float, float, int]], title: str) -> Path:
    """(short label, kbit/s, MAD, delay) per coder: a scatter; colour says the delay."""
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    fig, ax = plt.subplots(figsize=(8.5, 5))
    for i, (label, kbps, mad, delay) in enumerate(points):
        ours = label.startswith("this system")
        color = "#d62728" if ours else ("#1f77b4" if delay == 0 else "#ff7f0e")
        ax.scatter([kbps], [mad], s=140 if ours else 45, marker="*" if ours else "o", color=color, zorder=3)
        # alternate the label side so neighbours do not overprint each other
        dy = 8 if i % 2 == 0 else -12
        ax.annotate(label, (kbps, mad), fontsize=7.5, xytext=(5, dy), textcoords="offset points", color=color)
    for delay, color in ((0, "#1f77b4"), (15, "#ff7f0e")):
        ax.scatter([], [], color=color, label=f"delay {delay} frames")
    ax.scatter([], [], color="#d62728", marker="*", s=140, label="this system (delay 0)")
    ax.set_xscale("log")
    ticks = [0.5, 1, 2, 3, 5, 8]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("bit rate at 30 fps (kbit/s, log scale)")
    ax.set_ylabel("MAD of P(expression) vs analysis end")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def jump_traces(path: Path, traces: Mapping[str, np.ndarray], corrupted: Sequence[int], title: str) -> Path:
    """Per-frame displacement (frame to frame) of the mouth-corner vertices, one line per approach."""
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for f in corrupted:
        ax.axvline(f, color="0.6", ls=":", lw=1)
    colors = plt.get_cmap("tab10")
    for i, (name, y) in enumerate(traces.items()):
        clean = "clean" in name
        # clean runs dashed and on top, so a corrupted run identical to its clean one still shows
        ax.plot(np.arange(1, len(y) + 1), y, ls="--" if clean else "-", lw=1.2 if clean else 2.2,
                color=colors(i // 2), alpha=0.9, label=name, zorder=3 if clean else 2)
    ax.set_xlabel("frame (dotted: corrupted frames)")
    ax.set_ylabel("mouth-corner move since previous frame (cm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def image_rows(path: Path, rows: Mapping[str, Sequence[tuple[str, np.ndarray]]], title: str) -> Path:
    """A grid of RGB images: one row per approach, one column per frame."""
    n_rows = len(rows)
    n_cols = max(len(r) for r in rows.values())
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(2.6 * n_cols, 2.8 * n_rows), squeeze=False)
    for r, (name, images) in enumerate(rows.items()):
        for c in range(n_cols):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(images):
                label, img = images[c]
                ax.imshow(img)
                ax.set_title(f"{name}\n{label}" if c == 0 else label, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def distribution_bars(path: Path, mean: np.ndarray, std: np.ndarray, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.bar(range(len(EXPRESSIONS)), mean, yerr=std, color=[EXPRESSION_COLOURS[e] for e in EXPRESSIONS], capsize=3)
    ax.axhline(1 / 6, color="k", ls=":", label="uniform (1/6)")
    ax.set_xticks(range(len(EXPRESSIONS)), EXPRESSIONS)
    ax.set_ylabel("mean P(expression) ± sd")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def lid_traces(path: Path, series: Mapping[str, np.ndarray], shut: Mapping[int, np.ndarray], title: str) -> Path:
    """Eyelid FAPs over frames, one panel per eye (series named 'FAP 19 ...' / 'FAP 20 ...'), the
    frames where that eye is shut shaded."""
    faps = sorted(shut)
    fig, axes = plt.subplots(len(faps), 1, figsize=(10, 2.6 * len(faps)), sharex=True, squeeze=False)
    styles = {"measured": ("0.15", "-", 2.0), "layered": ("tab:red", "--", 1.5), "9 bytes": ("tab:blue", ":", 1.5)}
    for ax, fap in zip(axes[:, 0], faps):
        mask = np.asarray(shut[fap], bool)
        for t in np.flatnonzero(mask):
            ax.axvspan(t - 0.5, t + 0.5, color="0.85", lw=0)
        for name, values in series.items():
            if not name.startswith(f"FAP {fap} "):
                continue
            colour, style, width = next(v for k, v in styles.items() if k in name)
            ax.plot(np.arange(len(values)), values, style, color=colour, lw=width, label=name)
        ax.axhline(1024, color="0.5", lw=0.8, ls="-.")
        ax.set_ylabel("IRISD")
        ax.legend(loc="upper left", fontsize=7)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("frame")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)
