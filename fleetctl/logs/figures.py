"""Replay figures (matplotlib, Agg) and the fleet animation (GIF via Pillow, MP4 via ffmpeg).

Files written into the output directory (mission frame ENU, metres, seconds from the log's start):

- ``trajectories_2d.png``: east/north path of each vehicle (start o, end x);
- ``trajectories_3d.png``: the same in 3-D (up = altitude above the mission origin);
- ``modes.png``: mode timeline per vehicle (colour = mode, thin bar = disarmed);
- ``fleet.png`` (two or more vehicles): min pair distance, λ2 of the proximity graph and the
  connected ticks over time, velocity spread;
- ``acceleration.png``: commanded acceleration (setpoint feed-forward or u_i/m_i) against
  achieved acceleration (finite differences of the logged velocity), norms [m/s²];
- ``fleet.gif`` / ``fleet.mp4`` with ``--animate``: the fleet on the tick time base with the
  proximity-graph edges for the radius r.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fleetctl.errors import ReplayError  # noqa: E402

MAX_PANELS = 6


def _label(res, k) -> str:
    return f"sysid {res.sysids[k]}"


def write_figures(res, out: Path) -> list[str]:
    """Write the PNG figures of a :class:`~fleetctl.logs.replay.ReplayResult`; return names."""
    out = Path(out)
    acc = res.acc
    t0 = res.t0
    files = []
    tracks = [acc.tracks[v] for v in acc.vids]
    have_pos = any(tr.pos.n for tr in tracks)
    if have_pos:
        fig, ax = plt.subplots(figsize=(6, 5))
        fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93)
        for k, tr in enumerate(tracks):
            d = tr.pos.data
            if d.size:
                ln, = ax.plot(d["p"][:, 0], d["p"][:, 1], lw=1, label=_label(res, k))
                ax.plot(d["p"][0, 0], d["p"][0, 1], "o", color=ln.get_color(), ms=4)
                ax.plot(d["p"][-1, 0], d["p"][-1, 1], "x", color=ln.get_color(), ms=5)
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("trajectories (ENU)")
        if len(tracks) <= 12:
            ax.legend(fontsize=7, loc="upper left")
        fig.savefig(out / "trajectories_2d.png", dpi=90)
        plt.close(fig)
        files.append("trajectories_2d.png")

        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
        for k, tr in enumerate(tracks):
            d = tr.pos.data
            if d.size:
                ax.plot(d["p"][:, 0], d["p"][:, 1], d["p"][:, 2], lw=1, label=_label(res, k))
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
        ax.set_zlabel("up [m]")
        ax.set_title("trajectories (ENU, 3-D)")
        fig.savefig(out / "trajectories_3d.png", dpi=90)
        plt.close(fig)
        files.append("trajectories_3d.png")

    if any(tr.modes for tr in tracks):
        names = []
        for tr in tracks:
            for m in tr.mode_names():
                if m not in names:
                    names.append(m)
        cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
        color = {m: cmap(i % cmap.N) for i, m in enumerate(names)}
        t_end = max([tr.t_last for tr in tracks if tr.samples] + [tr.modes[-1][0] for tr in tracks if tr.modes]) - t0
        fig, ax = plt.subplots(figsize=(8, 1.2 + 0.45 * len(tracks)))
        fig.subplots_adjust(left=0.12, right=0.78, bottom=0.7 / (1.2 + 0.45 * len(tracks)),
                            top=1 - 0.35 / (1.2 + 0.45 * len(tracks)))
        for k, tr in enumerate(tracks):
            segs = tr.modes
            for j, (ts, m, armed) in enumerate(segs):
                te = (segs[j + 1][0] - t0) if j + 1 < len(segs) else t_end
                h = 0.7 if armed else 0.25
                ax.barh(k, te - (ts - t0), left=ts - t0, height=h, color=color[m], edgecolor="none")
        ax.set_yticks(range(len(tracks)), [_label(res, k) for k in range(len(tracks))])
        ax.set_xlabel("time [s]")
        ax.set_title("flight modes (thick = armed)")
        handles = [plt.Rectangle((0, 0), 1, 1, color=color[m]) for m in names]
        ax.legend(handles, names, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        fig.savefig(out / "modes.png", dpi=90)
        plt.close(fig)
        files.append("modes.png")

    tk = acc.ticks.data
    if len(tracks) >= 2 and tk.size and np.isfinite(tk["min_sep"]).any():
        fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        fig.subplots_adjust(left=0.13, right=0.97, bottom=0.08, top=0.95, hspace=0.15)
        t = tk["t"] - t0
        axs[0].plot(t, tk["min_sep"], lw=1)
        axs[0].set_ylabel("min pair distance [m]")
        if acc.radius is not None:
            axs[1].plot(t, tk["lambda2"], lw=1, label="λ2")
            bad = (tk["n_alive"] >= 2) & ~tk["connected"]
            if bad.any():
                axs[1].plot(t[bad], np.zeros(bad.sum()), "r|", ms=8, label="disconnected")
            axs[1].legend(fontsize=7, loc="upper right")
        axs[1].set_ylabel("λ2 (r = %s)" % (acc.radius if acc.radius is None or acc.radius.ndim == 0 else "r_i"))
        axs[2].plot(t, tk["vel_spread"], lw=1)
        axs[2].set_ylabel("velocity spread [m/s]")
        axs[2].set_xlabel("time [s]")
        axs[0].set_title("fleet separation and connectivity")
        fig.savefig(out / "fleet.png", dpi=90)
        plt.close(fig)
        files.append("fleet.png")

    panels = [k for k, tr in enumerate(tracks) if tr.pos.n > 2][:MAX_PANELS]
    if panels:
        h = 1.8 + 1.6 * len(panels)
        fig, axs = plt.subplots(len(panels), 1, figsize=(7, h), sharex=True, squeeze=False)
        fig.subplots_adjust(left=0.15, right=0.97, bottom=0.6 / h, top=1 - 0.4 / h, hspace=0.15)
        for ax, k in zip(axs[:, 0], panels):
            tr = tracks[k]
            d = tr.pos.data
            tt = d["t"]
            ok = np.diff(tt, prepend=tt[0] - 1) > 0
            d = d[ok]
            if d.size > 2:
                a = np.gradient(d["v"], d["t"], axis=0)
                ax.plot(d["t"] - t0, np.linalg.norm(a, axis=1), lw=0.8, label="achieved (d v / dt)")
            s = tr.sp.data
            if s.size and np.isfinite(s["a"]).any():
                ax.plot(s["t"] - t0, np.linalg.norm(s["a"], axis=1), lw=0.8, label="commanded")
            ax.set_ylabel(f"|a| [m/s²]\n{_label(res, k)}", fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axs[-1, 0].set_xlabel("time [s]")
        axs[0, 0].set_title("commanded vs achieved acceleration")
        fig.savefig(out / "acceleration.png", dpi=90)
        plt.close(fig)
        files.append("acceleration.png")
    return files


def write_animation(res, out: Path, fmt: str = "gif", max_frames: int = 200, fps: int = 10,
                    size: int = 480) -> str:
    """Animate the fleet (tick time base, ENU east/north) with its proximity-graph edges.

    Frames are drawn directly with Pillow (matplotlib's per-frame text layout is ~100x slower):
    vehicles as dots coloured per vehicle, edges ||p_i - p_j|| < r in grey, a 1-2-5 scale bar
    and the time. GIF by Pillow; ``fmt="mp4"`` through imageio's ffmpeg plugin when installed.
    """
    from PIL import Image, ImageDraw

    acc = res.acc
    tk = acc.ticks.data
    if tk.size == 0 or not np.isfinite(tk["p"]).any():
        raise ReplayError(f"{res.inputs.path}: --animate: no positions to animate")
    step = max(1, int(np.ceil(tk.size / max_frames)))
    frames = tk[::step]
    P = frames["p"]
    xy = P[..., :2]
    lo = np.nanmin(xy.reshape(-1, 2), axis=0)
    hi = np.nanmax(xy.reshape(-1, 2), axis=0)
    span = max(float(np.max(hi - lo)), 1.0) * 1.1
    mid = (lo + hi) / 2
    margin = 30
    scale = (size - 2 * margin) / span

    def px(q):
        return (margin + (q[..., 0] - mid[0] + span / 2) * scale,
                size - margin - (q[..., 1] - mid[1] + span / 2) * scale)

    r = None if acc.radius is None else (float(acc.radius) if acc.radius.ndim == 0 else float(np.min(acc.radius)))
    cmap = plt.get_cmap("tab10")
    N = P.shape[1]
    # palette images: no per-frame colour quantisation (the slow part of GIF writing)
    palette = [255, 255, 255, 150, 150, 150, 0, 0, 0, 160, 160, 160]
    for i in range(10):
        palette += [int(255 * c) for c in cmap(i)[:3]]
    palette += [0] * (768 - len(palette))
    cols = [4 + (i % 10) for i in range(N)]
    bar = 10 ** np.floor(np.log10(span / 4))
    for m in (1, 2, 5):
        if m * bar * scale > (size - 2 * margin) / 8:
            bar = m * bar
            break
    d = acc.dim
    images = []
    for k in range(len(frames)):
        im = Image.new("P", (size, size), 0)
        im.putpalette(palette)
        dr = ImageDraw.Draw(im)
        dr.rectangle([margin, margin, size - margin, size - margin], outline=3)
        p = P[k]
        ok = np.flatnonzero(np.isfinite(p).all(1))
        X, Y = px(p)
        if r is not None and ok.size >= 2:
            q = p[ok, :d]
            D = np.linalg.norm(q[:, None] - q[None, :], axis=-1)
            for a, b in zip(*np.nonzero(np.triu(D < r, 1))):
                i, j = ok[a], ok[b]
                dr.line([X[i], Y[i], X[j], Y[j]], fill=1, width=1)
        for i in ok:
            dr.ellipse([X[i] - 4, Y[i] - 4, X[i] + 4, Y[i] + 4], fill=cols[i])
        dr.line([margin, size - margin / 2, margin + bar * scale, size - margin / 2], fill=2, width=2)
        dr.text((margin + bar * scale + 5, size - margin / 2 - 6), f"{bar:g} m", fill=2)
        dr.text((margin, 8), f"t = {frames['t'][k] - res.t0:7.1f} s   east ->, north ^"
                + (f"   edges: d < {r:g} m" if r is not None else ""), fill=2)
        images.append(im)
    if fmt == "mp4":
        name = "fleet.mp4"
        try:
            import imageio.v3 as iio

            iio.imwrite(out / name, [np.asarray(im.convert("RGB")) for im in images], fps=fps)
        except Exception as e:  # no ffmpeg plugin / binary
            raise ReplayError(f"--animate mp4 needs imageio-ffmpeg ({type(e).__name__}: {e}); use the default GIF") from None
    else:
        name = "fleet.gif"
        images[0].save(out / name, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return name
