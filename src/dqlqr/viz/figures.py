r"""The paper's figure panels from traces, drawn with matplotlib (Agg, no pyplot state).

One figure, four groups of panels (Figs. 1 and 2 of the paper):

- *left*: the end-effector translation ``t(t) = 2 D(h) r(h)*`` per axis (x, y, z) against the
  reference ``t_d(t)`` (dashed);
- *centre*: the orientation, the four components of the rotation quaternion ``r = P(h)``
  against ``r_d = P(h_d)``. ``h`` and ``-h`` are the same pose, so each trace's ``r`` is drawn
  with the sign that puts it on the side of ``r_d`` (one sign per trace, so curves stay
  continuous);
- *top right*: the control effort ``||u(t)||`` (``u = -N qdot``, Eq. (5));
- *bottom right*: the end-effector path in 3D against the reference.

matplotlib is imported inside the functions, so ``import dqlqr`` stays light.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError
from dqlqr.files import atomic_write_bytes, check_output_path

Array = NDArray[np.float64]

#: Size of a figure in inches and its resolution: 1500 x 850 pixels by default.
FIGSIZE = (15.0, 8.5)
DPI = 100
FORMATS = ("png", "pdf", "svg")

FIG1_TITLE = (
    "Fig. 1. End effector translation (left) and orientation (center), control effort "
    "(top right) and trajectory (bottom right): the linear-quadratic optimal controller "
    "with different parameters"
)
FIG2_TITLE = (
    "Fig. 2. End effector translation (left) and orientation (center), control effort "
    "(top right) and trajectory (bottom right): the optimal controller against the "
    "proportional gain controllers"
)

Traces = Mapping[str, Any] | Sequence[Any]


def plot_trace(
    traces: Traces | Any,
    path: str | Path,
    *,
    title: str | None = None,
    figsize: tuple[float, float] = FIGSIZE,
    dpi: int = DPI,
) -> Path:
    """Draw the paper's panels for one or more traces and write the image; returns the path.

    ``traces`` is ``{label: trace}``, a list of traces (labelled from ``trace.meta``), or one
    trace. Each needs ``t`` (K,), ``h``, ``h_d`` and ``u`` (K, 8). The format follows the
    suffix of ``path`` (``.png``, ``.pdf``, ``.svg``; PNG without one). The file is written
    atomically; a missing output folder raises :class:`InputError`.
    """
    path = Path(path)
    fmt = figure_format(path)
    labelled = _labelled(traces)
    data = {label: panel_arrays(label, tr) for label, tr in labelled.items()}
    fig = _figure(data, title, figsize, dpi)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
    return path


def figure1(traces_lqr: Traces, path: str | Path, **kwargs: Any) -> Path:
    """Fig. 1: the LQR for ``r = 0.1, 0.05, 0.001`` (pass them as ``{label: trace}`` or a list)."""
    return plot_trace(traces_lqr, path, title=kwargs.pop("title", FIG1_TITLE), **kwargs)


def figure2(trace_lqr: Any, trace_k: Any, trace_kff: Any, path: str | Path, **kwargs: Any) -> Path:
    """Fig. 2: the LQR with ``r = 0.001`` against the K and K+FF controllers (``k = 10``)."""
    traces: dict[str, Any] = {}
    for trace, default in ((trace_lqr, "LQR"), (trace_k, "K"), (trace_kff, "K+FF")):
        label = trace_label(trace, default)
        traces[label if label not in traces else f"{label} ({default})"] = trace
    return plot_trace(traces, path, title=kwargs.pop("title", FIG2_TITLE), **kwargs)


def plot_error_effort(
    traces: Traces | Any,
    path: str | Path,
    *,
    title: str | None = None,
    figsize: tuple[float, float] = (10.0, 6.5),
    dpi: int = DPI,
) -> Path:
    """Two panels over time, one curve per trace: the error ``||e(t)||`` (log scale) and the
    effort ``||u(t)||`` (``dqlqr optimality --plot``: the run against the optimum).

    ``traces`` as for :func:`plot_trace`; each needs ``t`` (K,), ``e`` and ``u`` (K, 8). The last
    row (``t_N``, where no command acts) is left out of the effort.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    fmt = figure_format(path)
    labelled = _labelled(traces)
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax_e = fig.add_subplot(2, 1, 1)
    ax_u = fig.add_subplot(2, 1, 2, sharex=ax_e)
    for i, (label, tr) in enumerate(labelled.items()):
        t = np.asarray(tr.t, dtype=np.float64)
        e = np.linalg.norm(np.asarray(tr.e, dtype=np.float64), axis=1)
        u = np.linalg.norm(np.asarray(tr.u, dtype=np.float64), axis=1)
        style: dict[str, Any] = {
            "color": f"C{i}",
            "linewidth": 1.4,
            "linestyle": "--" if i else "-",
        }
        ax_e.plot(t, np.maximum(e, 1e-16), label=label, **style)
        ax_u.plot(t[:-1], u[:-1], label=label, **style)
    ax_e.set_yscale("log")
    ax_e.set_ylabel(r"$\|e(t)\|$")
    ax_e.set_title("tracking error")
    ax_e.tick_params(labelbottom=False)
    ax_u.set_ylabel(r"$\|u(t)\|$ (1/s)")
    ax_u.set_xlabel("$t$ (s)")
    ax_u.set_title("effort (the velocity the arm realises, $u = -N\\dot q$)")
    for ax in (ax_e, ax_u):
        ax.grid(True, alpha=0.3)
    ax_e.legend(frameon=False)
    if title:
        fig.suptitle(title, fontsize=11, wrap=True)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
    return path


# ------------------------------------------------------------------------------ drawing


def _figure(
    data: dict[str, dict[str, Array]], title: str | None, figsize: tuple[float, float], dpi: int
) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    # one nested grid per column, so each column's labels only push its own panels
    outer = fig.add_gridspec(1, 3, width_ratios=[1.0, 1.0, 1.15])
    left = outer[0, 0].subgridspec(3, 1)
    middle = outer[0, 1].subgridspec(4, 1)
    torques = [d for d in data.values() if "tau" in d]
    distances = [d for d in data.values() if "distances" in d]
    right = outer[0, 2].subgridspec(2 + bool(torques) + bool(distances), 1)
    ax_t = [fig.add_subplot(left[0, 0])]
    ax_t += [fig.add_subplot(left[i, 0], sharex=ax_t[0]) for i in (1, 2)]
    ax_r = [fig.add_subplot(middle[i, 0], sharex=ax_t[0]) for i in range(4)]
    ax_u = fig.add_subplot(right[0, 0], sharex=ax_t[0])
    ax_tau = fig.add_subplot(right[1, 0], sharex=ax_t[0]) if torques else None
    row = 1 + bool(torques)
    ax_d = fig.add_subplot(right[row, 0], sharex=ax_t[0]) if distances else None
    ax_3d = fig.add_subplot(right[row + bool(distances), 0], projection="3d")

    reference_style: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.0}
    refs = _distinct_references(data)
    for i, (label, d) in enumerate(data.items()):
        color = f"C{i}"
        for a, ax in enumerate(ax_t):
            ax.plot(d["t"], d["p"][:, a], color=color, linewidth=1.4, label=label)
        for a, ax in enumerate(ax_r):
            ax.plot(d["t"], d["r"][:, a], color=color, linewidth=1.4)
        ax_u.plot(d["t"], d["u"], color=color, linewidth=1.4, label=label)
        if ax_tau is not None and "tau" in d:
            ax_tau.plot(d["t"], d["tau"], color=color, linewidth=1.2)
        if ax_d is not None and "distances" in d:
            for j, name in enumerate(d["pair_labels"]):
                style = "-" if len(d["pair_labels"]) == 1 else ("-", "-.", ":", "--")[j % 4]
                ax_d.plot(d["t"], d["distances"][:, j], color=color, linestyle=style,
                          linewidth=1.2, label=f"{label}: {name}")  # fmt: skip
                ax_d.axhline(d["margins"][j], color="grey", linestyle="--", linewidth=0.8)
        ax_3d.plot(*d["p"].T, color=color, linewidth=1.4)
        ax_3d.scatter(*d["p"][0], color=color, s=18, depthshade=False)
    for n, d in enumerate(refs):
        ref_label = "reference" if n == 0 else None
        for a, ax in enumerate(ax_t):
            ax.plot(d["t"], d["p_d"][:, a], label=ref_label, **reference_style)
        for a, ax in enumerate(ax_r):
            ax.plot(d["t"], d["r_d"][:, a], **reference_style)
        ax_3d.plot(*d["p_d"].T, label=ref_label, **reference_style)

    for ax, name in zip(ax_t, "xyz", strict=True):
        ax.set_ylabel(f"${name}$ (m)")
        ax.grid(True, alpha=0.3)
    ax_t[0].set_title("end-effector translation")
    for ax, name in zip(ax_r, ("w", "x", "y", "z"), strict=True):
        ax.set_ylabel(f"$r_{name}$")
        ax.grid(True, alpha=0.3)
    ax_r[0].set_title("end-effector orientation (rotation quaternion)")
    for ax in (*ax_t[:-1], *ax_r[:-1]):
        ax.tick_params(labelbottom=False)
    ax_t[-1].set_xlabel("$t$ (s)")
    ax_r[-1].set_xlabel("$t$ (s)")
    ax_u.set_title("control effort")
    ax_u.set_ylabel(r"$\|u(t)\|$ (1/s)")
    ax_u.set_xlabel("$t$ (s)")
    ax_u.grid(True, alpha=0.3)
    if ax_tau is not None:
        ratio = all(bool(d["tau_ratio"]) for d in torques)
        ax_tau.set_title("joint torques (dynamic plant)")
        ax_tau.set_ylabel(r"$\max_i |\tau_i| / \tau_{\max,i}$" if ratio else r"$\|\tau\|$ (N m)")
        ax_tau.set_xlabel("$t$ (s)")
        ax_tau.grid(True, alpha=0.3)
    if ax_d is not None:
        ax_d.set_title("obstacle distances (dashed: the margins)")
        ax_d.set_ylabel("$d$ (m)")
        ax_d.set_xlabel("$t$ (s)")
        ax_d.grid(True, alpha=0.3)
        ax_d.legend(fontsize=6, loc="upper right")
    ax_3d.set_title("end-effector trajectory")
    ax_3d.set_xlabel("$x$ (m)")
    ax_3d.set_ylabel("$y$ (m)")
    ax_3d.set_zlabel("$z$ (m)")
    _equal_aspect_3d(ax_3d, np.concatenate([d[k] for d in data.values() for k in ("p", "p_d")]))
    ax_t[0].set_xlim(
        min(float(d["t"][0]) for d in data.values()), max(float(d["t"][-1]) for d in data.values())
    )

    handles, labels = ax_t[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False)
    if title:
        fig.suptitle(title, fontsize=11, wrap=True)
    return fig


def _equal_aspect_3d(ax: Any, points: Array) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    center, half = 0.5 * (lo + hi), max(0.5 * float(np.max(hi - lo)), 1e-3)
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _distinct_references(data: dict[str, dict[str, Array]]) -> list[dict[str, Array]]:
    """The references to draw: one, unless the traces track different ones."""
    refs: list[dict[str, Array]] = []
    for d in data.values():
        same = any(
            r["t"].shape == d["t"].shape
            and np.allclose(r["t"], d["t"])
            and np.allclose(r["p_d"], d["p_d"], atol=1e-9)
            for r in refs
        )
        if not same:
            refs.append(d)
    return refs


def panel_arrays(label: str, trace: Any) -> dict[str, Array]:
    """What the panels draw: ``t``, ``p``/``p_d`` (K, 3), ``r``/``r_d`` (K, 4), ``u`` (K,), and
    for a run on the dynamic plant ``tau`` (K,): ``max_i |tau_i| / effort_i`` (the URDF's
    ``effort``, as ``meta["plant"]`` records it), or ``||tau||`` without efforts; for a run with
    obstacles, ``distances`` (K, pairs) of each (obstacle, arm sphere) pair with their
    ``margins`` and ``pair_labels`` (:mod:`dqlqr.constraints`), coal's obstacles (the
    self-collision of ``[collisions]``, the shapes) as the closest of their pairs."""
    fields = {}
    for name in ("t", "h", "h_d", "u"):
        if not hasattr(trace, name):
            raise InputError(f"trace {label!r}: has no field {name!r} (expected a dqlqr Trace)")
        fields[name] = np.asarray(getattr(trace, name), dtype=np.float64)
    t = fields["t"]
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"trace {label!r}: t must be a vector of >= 2 times, got {t.shape}")
    for name in ("h", "h_d", "u"):
        if fields[name].shape != (t.size, 8):
            raise InputError(
                f"trace {label!r}: {name} must have shape ({t.size}, 8), got {fields[name].shape}"
            )
    h, h_d = fields["h"], fields["h_d"]
    r, r_d = dq.rotation(h), dq.rotation(h_d)
    sign = 1.0 if float(np.sum(r * r_d)) >= 0.0 else -1.0
    out = {
        "t": t,
        "p": dq.translation(h),
        "p_d": dq.translation(h_d),
        "r": sign * r,
        "r_d": r_d,
        "u": np.linalg.norm(fields["u"], axis=1),
    }
    tau = (getattr(trace, "records", None) or {}).get("tau")
    if tau is not None and np.shape(tau)[0] == t.size:
        tau = np.asarray(tau, dtype=np.float64)
        effort = ((getattr(trace, "meta", None) or {}).get("plant") or {}).get("effort")
        e = np.asarray(effort, dtype=np.float64) if effort is not None else None
        if e is not None and e.shape == tau.shape[1:] and np.all(e > 0):
            out["tau"] = np.max(np.abs(tau) / e, axis=1)
        else:
            out["tau"] = np.linalg.norm(tau, axis=1)
        out["tau_ratio"] = np.array(e is not None and "tau" in out)
    d = (getattr(trace, "records", None) or {}).get("distances")
    report = ((getattr(trace, "meta", None) or {}).get("constraints")) or {}
    pairs = report.get("pairs") or []
    if d is not None and np.ndim(d) == 2 and np.shape(d) == (t.size, len(pairs)) and pairs:
        obstacles = report.get("obstacles", [])
        margins = {o["name"]: float(o["margin"]) for o in obstacles}
        d = np.asarray(d, dtype=np.float64)
        # a plane's or sphere's pairs one line each; coal's obstacles (the self-collision, the
        # shapes: a pair per arm geometry) as the closest of their pairs
        coal = {o["name"] for o in obstacles if o.get("kind") not in ("plane", "sphere")}
        cols, margin, labels = [], [], []
        for j, p in enumerate(pairs):
            if p["obstacle"] not in coal:
                cols.append(d[:, j])
                margin.append(margins.get(p["obstacle"], 0.0))
                labels.append(f"{p['obstacle']} / {p['frame']}")
        for name in sorted(coal):
            idx = [j for j, p in enumerate(pairs) if p["obstacle"] == name]
            if idx:
                cols.append(d[:, idx].min(axis=1))
                margin.append(margins.get(name, 0.0))
                labels.append(f"{name} (closest of {len(idx)} pairs)")
        out["distances"] = np.stack(cols, axis=1)
        out["margins"] = np.array(margin)
        out["pair_labels"] = np.array(labels, dtype=object)
    return out


def _labelled(traces: Traces | Any) -> dict[str, Any]:
    if isinstance(traces, Mapping):
        out = {str(k): v for k, v in traces.items()}
    elif hasattr(traces, "t"):
        out = {trace_label(traces, "trace"): traces}
    elif isinstance(traces, Sequence) and not isinstance(traces, str | bytes):
        out = {}
        for i, tr in enumerate(traces):
            label = trace_label(tr, f"trace {i + 1}")
            out[label if label not in out else f"{label} ({i + 1})"] = tr
    else:
        raise InputError(
            f"traces: expected {{label: trace}}, a list of traces or one trace, "
            f"got {type(traces).__name__}"
        )
    if not out:
        raise InputError("traces: nothing to plot (expected at least one trace)")
    return out


def trace_label(trace: Any, default: str) -> str:
    """``"LQR r=0.001"``, ``"K k=10"``, ``"K+FF k=10"`` from ``trace.meta["controller"]``."""
    ctrl = (getattr(trace, "meta", None) or {}).get("controller") or {}
    kind = ctrl.get("kind")
    if kind in ("k", "kff") and isinstance(ctrl.get("k"), int | float):
        return f"{'K' if kind == 'k' else 'K+FF'} k={ctrl['k']:g}"
    if kind == "lqr":
        r = (ctrl.get("weights") or {}).get("r")
        return f"LQR r={r:g}" if isinstance(r, int | float) else "LQR"
    return default


def figure_format(path: Path, example: str = "fig.png") -> str:
    """The image format ``path``'s suffix names (PNG without one), the output path checked
    (:func:`dqlqr.files.check_output_path`); an :class:`InputError` for another suffix."""
    fmt = path.suffix.lower().lstrip(".") or "png"
    if fmt not in FORMATS:
        raise InputError(
            f"{path}: cannot write a {path.suffix!r} figure; use one of "
            + ", ".join(f".{f}" for f in FORMATS)
        )
    check_output_path(path, example=example)
    return fmt
