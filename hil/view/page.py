"""The Bokeh document of the view: built once per browser page, fed from a ViewModel every UPDATE_MS.

    left:  a time window of the last N seconds (``window``, default
           WINDOW_S, settable in the page; 0 shows the whole run) of x, y, z
           against the vehicle clock: the placed reference (what the infant
           did), the setpoint sent (the feasible reference, after the guard's
           shaping), the vehicle's own position; the fence faces as dashed
           lines; the title carries the error and lag so far. Below them the
           vehicle's attitude in the same window, and the whole run, whose
           shaded box is the window (drag it to look back).
    right: the session's state (the phase line, mode, armed, link and mocap
           health, battery, attitude, failsafes), the result panel (MSE, DTW
           and lag of metrics.json once the run has them), the lab box from
           above and from the side with the fence, its margin and the floor,
           and the latest events.

Every data source has a ``name`` (reference, setpoint, vehicle, mocap,
attitude, plan), so a script or a test can read the page's state through
BokehJS (``Bokeh.documents[0].get_model_by_name("vehicle").data``); so do the
window control (``window``), the windowed time range (``window_range``) and
the panels (``status``, ``result``, ``events``).
"""

from __future__ import annotations

import bisect
import html
from typing import Any, Mapping, Sequence

from firmware_model.wire import mavlink
from hil.view.model import AXES3, Status, ViewModel, attitude_deg

UPDATE_MS = 400  # ms between pulls from the model (a browser redraws five plots each time)
ROLLOVER = 50_000  # points kept per source (about 16 min of 50 Hz telemetry)
WINDOW_S = 10.0  # s of the time window by default (a kick lasts about a second: ten of them fit)
MIN_PAD = {"m": 0.005, "deg": 0.5}  # half the smallest span a windowed y axis shows (a still vehicle's noise)
COLORS = {"reference": "#222222", "setpoint": "#ff7f0e", "vehicle": "#1f77b4", "mocap": "#2ca02c", "pose": "#8c564b"}
AXIS_COLORS = {"x": "#1f77b4", "y": "#9467bd", "z": "#d62728", "roll": "#1f77b4", "pitch": "#d62728",
               "yaw": "#7f7f7f"}
LABELS = {"reference": "reference (ankle, placed)", "setpoint": "setpoint sent (feasible reference)",
          "vehicle": "vehicle (its estimate)", "mocap": "mocap (bridge state)",
          "pose": "ankle (pose samples, placed; hil live)"}
SERIES = {  # source name -> (topic, time field, position field)
    "reference": ("/flight", "t_session", "ref"),
    "setpoint": ("/setpoint", "t", "pos"),
    "vehicle": ("/vehicle/local_position", "t", "pos"),
    "mocap": ("/mocap/state", "t", "pos"),
    "pose": ("/pose", "t_session", "lab"),  # `hil live`: each accepted sample at its capture instant
}
ANGLES = ("roll", "pitch", "yaw")
WHOLE_EVERY = 5  # the whole-run and lab-box figures draw every 5th vehicle sample (10 Hz of 50 Hz): cheaper pages
LANDED_NAMES = {mavlink.LANDED_UNDEFINED: "undefined", mavlink.LANDED_ON_GROUND: "on the ground",
                mavlink.LANDED_IN_AIR: "in the air", mavlink.LANDED_TAKEOFF: "taking off",
                mavlink.LANDED_LANDING: "landing"}  # MAV_LANDED_STATE


def _columns(records: list[tuple[int, dict[str, Any]]], tkey: str, pkey: str) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {"t": [], "x": [], "y": [], "z": []}
    for _, doc in records:
        t = doc.get(tkey)
        if t is None:
            continue
        cols["t"].append(float(t))
        for i, a in enumerate(AXES3):
            cols[a].append(float(doc[pkey][i]))
    return cols


def _attitude_columns(records: list[tuple[int, dict[str, Any]]]) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {"t": [], "roll": [], "pitch": [], "yaw": []}
    for _, doc in records:
        cols["t"].append(float(doc["t"]))
        for name, deg in zip(ANGLES, attitude_deg(doc["q"]), strict=True):
            cols[name].append(deg)
    return cols


def _num(v: float | None, fmt: str, unit: str = "") -> str:
    return "n/a" if v is None else f"{format(v, fmt)}{unit}"


def phase_line_html(s: Status, session: dict[str, Any] | None) -> str:
    """Return the phase line: every phase of the session, the current one marked, skipped ones struck through."""
    e = html.escape
    phases = list((session or {}).get("phases") or ())
    if not phases:  # a replay of a session recorded before the phases were: its last phase only
        return f"phase: <b>{e(s.phase_name or s.phase or ('waiting' if s.live else 'not recorded'))}</b>"
    now = phases.index(s.phase_name) if s.phase_name in phases else -1
    out = []
    for k, name in enumerate(phases):
        if k == now:
            colour = "#b00" if s.ended and not s.ended.endswith("completed") else "#060"
            out.append(f"<b style='color:white;background:{colour};padding:0 3px'>{e(name)}</b>")
        elif name in s.phases_seen:
            out.append(f"<span style='color:#333'>{e(name)}</span>")
        elif k < now:
            out.append(f"<s style='color:#aaa'>{e(name)}</s>")
        else:
            out.append(f"<span style='color:#bbb'>{e(name)}</span>")
    return "phase: " + " &rsaquo; ".join(out)


def _link_html(s: Status) -> str:
    if not s.live:
        return "link: <b>replay</b> of a recorded session (no live link)"
    if s.ended:  # fly closed its link at the end: an old heartbeat is no fault then
        return "link: closed at the end of the session"
    hb_ok = s.heartbeat_age_s is not None and s.heartbeat_age_s < 1.5
    colour = "green" if hb_ok else "red"
    return (f"link: <span style='color:{colour}'>heartbeat {_num(s.heartbeat_age_s, '.1f', ' s')} ago</span>, "
            f"telemetry {s.rx_hz:.0f} Hz")


def _mocap_html(s: Status) -> str:
    if s.mocap_age_s is None:
        mocap = "mocap: none (vehicle estimate)"
    elif not s.live:
        mocap = "mocap: recorded"
    else:
        mocap_ok = s.mocap_age_s < 0.5
        mocap = (f"<span style='color:{'green' if mocap_ok else 'red'}'>mocap {_num(s.mocap_age_s, '.2f', ' s')} ago,"
                 f" {s.mocap_hz:.0f} Hz</span>")
    if s.vision_ok is None:
        vision = "not recorded" if not s.live else "?"
    else:
        vision = "healthy" if s.vision_ok else "<span style='color:red'>unhealthy</span>"
    return f"{mocap}; vision position {vision}"


def _vehicle_html(s: Status) -> str:
    remaining = "not reported" if s.battery_remaining is None else f"{s.battery_remaining} %"
    battery = f"battery {_num(s.battery_v, '.2f', ' V')}, remaining {remaining}"
    if s.attitude_deg is None:
        return f"{battery}<br>attitude: n/a"
    roll, pitch, yaw = (round(a, 1) + 0.0 for a in s.attitude_deg)  # + 0.0: no "-0.0" for a level vehicle
    return (f"{battery}<br>attitude roll {roll:+.1f}&deg;, pitch {pitch:+.1f}&deg;, yaw {yaw:+.1f}&deg; "
            f"<span style='color:#777'>(lab frame, z up)</span>")


def _live_html(s: Status) -> str:
    """Return the `hil live` line (protocol phase, kicks, rewards) with its break, or "" for other sessions."""
    if s.protocol is None:
        return ""
    rewards = ", ".join(f"{n} {html.escape(outcome)}" for outcome, n in sorted(s.rewards.items())) or "none"
    return f"protocol: <b>{html.escape(s.protocol)}</b>; kicks {s.kicks}; rewards {rewards}<br>"


def status_html(s: Status, session: dict[str, Any] | None) -> str:
    """Return the status panel's HTML (escaped text only, no script)."""
    e = html.escape
    head = (f"<b>{e(session['trajectory'])}</b> - {e(session['controller'])} ({e(session['mode'])}), "
            f"{e(session['vehicle'])}<br>") if session else ""
    landed = "?" if s.landed_state is None else LANDED_NAMES.get(s.landed_state, str(s.landed_state))
    fs = ("<span style='color:red'><b>failsafe:</b> " + e(s.failsafes[-1]) + "</span>") if s.failsafes \
        else "failsafe: none"
    colour = "green" if s.ended and s.ended.endswith("completed") else "#b00"
    ended = (f"<br><b style='color:{colour}'>{e(s.ended)}</b>" + ("" if not s.live else
             " <span style='color:#777'>(fly ends its view next: this page keeps its last picture)</span>")) \
        if s.ended else ""
    return (f"{head}{phase_line_html(s, session)}<br>{_live_html(s)}"
            f"mode {e(s.mode)}, {'<b>ARMED</b>' if s.armed else 'disarmed'}, {e(landed)}<br>"
            f"{_link_html(s)}<br>{_mocap_html(s)}<br>{_vehicle_html(s)}<br>"
            f"{fs}; rows scored: {s.rows}{ended}")


def result_html(s: Status) -> str:
    """Return the result panel's HTML: the run's MSE, DTW and lag per axis, as in metrics.json."""
    r = s.result
    if r is None:
        return ("<span style='color:#888'>result (MSE, DTW, lag of metrics.json): "
                + ("when the session has ended" if s.live else "this run has no metrics.json") + "</span>")
    e = html.escape
    cell = "style='padding:0 8px;text-align:right'"
    rows = "".join(
        f"<tr><td>{a}</td><td {cell}>{_num(None if r['mse'].get(a) is None else r['mse'][a] * 1e3, '.3f')}</td>"
        f"<td {cell}>{_num(r['dtw'].get(a), '.3f')}</td><td {cell}>{_num(r['lag_s'].get(a), '+.3f')}</td></tr>"
        for a in AXES3 if a in r["mse"])
    verdict = e(str(r.get("result") or "finished"))
    fs = f"; failsafe {e(r['failsafe'])}" if r.get("failsafe") else ""
    return (f"<b>result: {verdict}</b>, {r['samples']} samples over {r['duration_s']:.2f} s{fs}"
            f"<table style='font-size:12px;border-collapse:collapse'><tr><th>axis</th>"
            f"<th {cell}>MSE [1e-3 m&sup2;]</th><th {cell}>DTW [m]</th><th {cell}>lag [s]</th></tr>{rows}</table>")


def events_html(s: Status) -> str:
    """Return the events panel's HTML: the latest events, failsafes in red."""
    out = []
    for text in s.events:
        color = "red" if "failsafe" in text or "ABORT" in text else "#333"
        out.append(f"<div style='color:{color}'>{html.escape(text)}</div>")
    return "<div style='font-family:monospace;font-size:11px'>" + "".join(out) + "</div>"


def axis_title(axis: str, s: Status) -> str:
    """Return an axis figure's title: error and lag so far."""
    f = s.axes[axis]
    return (f"{axis}: error rms {_num(f.rms_mm, '.1f', ' mm')}, now {_num(f.last_mm, '+.1f', ' mm')}, "
            f"lag {_num(f.lag_s, '+.3f', ' s')}")


def window_span(sources: Sequence[Mapping[str, Any]], keys: tuple[str, ...], window_s: float,
                pad_min: float) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """Return ((t0, t1), (lo, hi)): the last ``window_s`` s of ``sources`` (0: all) and the span of ``keys`` there.

    ``t1`` is the newest time of any source; ``lo``/``hi`` bound the values of
    every key of every source within [t0, t1], padded by a tenth of their span
    (at least ``pad_min``), so the window's kicks fill the plot's height.
    """
    ends = [d["t"][-1] for d in sources if d["t"]]
    if not ends:
        return None
    t1 = max(ends)
    t0 = t1 - window_s if window_s > 0 else min(min(d["t"][0] for d in sources if d["t"]), t1 - 1.0)
    lo, hi = float("inf"), float("-inf")
    for d in sources:
        k = bisect.bisect_left(d["t"], t0)
        for key in keys:
            part = d[key][k:]
            if part:
                lo, hi = min(lo, min(part)), max(hi, max(part))
    if lo > hi:
        return (t0, t1), (-pad_min, pad_min)
    pad = max(0.1 * (hi - lo), pad_min)
    return (t0, t1), (lo - pad, hi + pad)


class Page:
    """One browser page: its Bokeh models and the read position in the model."""

    def __init__(self, doc: Any, model: ViewModel) -> None:
        from bokeh.models import ColumnDataSource, Range1d  # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.models.widgets import Div, Spinner  # lazy: bokeh (~3 s to import), only when this runs

        self.model = model
        self.sources = {name: ColumnDataSource(data={"t": [], "x": [], "y": [], "z": []}, name=name)
                        for name in SERIES}
        self.attitude = ColumnDataSource(data={"t": [], "roll": [], "pitch": [], "yaw": []}, name="attitude")
        self.plan = ColumnDataSource(data={"x": [], "y": [], "z": []}, name="plan")
        self.whole_vehicle = ColumnDataSource(data={"t": [], "x": [], "y": [], "z": []}, name="whole_vehicle")
        self.now = ColumnDataSource(data={"x": [], "y": [], "z": []}, name="vehicle_now")
        self.read = {name: 0 for name in SERIES}
        self.read_attitude = 0
        self.status = Div(text="waiting for the session...", width=470, name="status")
        self.result = Div(text="", width=470, name="result")
        self.events = Div(text="", width=470, name="events")
        self.window = Spinner(title="time window [s] (0: the whole run)", low=0.0, step=1.0, value=WINDOW_S,
                              width=200, name="window")
        self.window.on_change("value", lambda _attr, _old, _new: self.apply_window())
        self.window_range = Range1d(start=0.0, end=WINDOW_S, name="window_range")  # shared by every windowed figure
        box: dict[str, list[float]] = {"l": [], "r": [], "b": [], "t": []}
        self.fence = {k: ColumnDataSource(data=dict(box)) for k in (("x", "y"), ("x", "z"))}
        self.inner = {k: ColumnDataSource(data=dict(box)) for k in (("x", "y"), ("x", "z"))}
        self.spans: list[tuple[Any, Any]] = []  # per axis figure: the fence's low and high face
        self.axis_figs = [self._axis_figure(a, legend=a == "y") for a in AXES3]  # y's line lies still: room above
        self.attitude_fig = self._attitude_figure()
        self.whole = self._whole_run_figure()
        self.top, self.side = self._box_figure("x", "y"), self._box_figure("x", "z")
        self.fence_drawn = False
        self.updates = 0  # update() calls so far (the view process waits for every page's last one)
        self.update()  # before the models join the document: filling them there is cheap
        doc.add_root(self._layout())
        doc.title = "kickflight live view"
        doc.add_periodic_callback(self.update, UPDATE_MS)

    def _layout(self) -> Any:
        from bokeh.layouts import column, row  # lazy: bokeh (~3 s to import), only when this runs

        return row(column(self.window, *self.axis_figs, self.attitude_fig, self.whole),
                   column(self.status, self.result, self.top, self.side, self.events))

    def _time_figure(self, title: str, height: int, y_label: str, **kw: Any) -> Any:
        from bokeh.plotting import figure  # lazy: bokeh (~3 s to import), only when this runs

        return figure(height=height, width=860, title=title, y_axis_label=y_label,
                      tools="pan,wheel_zoom,box_zoom,reset,save", **kw)

    def _axis_figure(self, axis: str, legend: bool) -> Any:
        from bokeh.models.annotations import Legend, Span  # lazy: bokeh (~3 s to import), only when this runs

        # y is constant in a sagittal-plane trajectory: its figure is the smallest
        fig = self._time_figure(axis, 120 if axis == "y" else 165, f"{axis} [m]", x_range=self.window_range)
        fig.y_range = _range(f"window_{axis}")
        items: list[tuple[str, list[Any]]] = []  # Any: bokeh types GlyphRenderer invariant in its glyph (Line)
        for name in ("reference", "setpoint", "vehicle"):
            dash = "dashed" if name == "setpoint" else "solid"
            r = fig.line("t", axis, source=self.sources[name], color=COLORS[name], line_width=1.6, line_dash=dash)
            items.append((LABELS[name], [r]))
        dots = fig.scatter("t", axis, source=self.sources["pose"], color=COLORS["pose"], size=3, alpha=0.6)
        items.append((LABELS["pose"], [dots]))
        if legend:  # one legend, inside the first figure: every figure keeps the same plot width and height
            fig.add_layout(Legend(items=items, orientation="horizontal", label_text_font_size="8pt",
                                  location="top_left", background_fill_alpha=0.6))

        def new_span() -> Span:
            return Span(location=0.0, dimension="width", line_color="red", line_dash="dashed", line_width=1,
                        visible=False)

        faces = (new_span(), new_span())
        for face in faces:
            fig.add_layout(face)
        self.spans.append(faces)
        return fig

    def _attitude_figure(self) -> Any:
        fig = self._time_figure("attitude (the vehicle's, lab frame z up: roll about x, pitch about y, yaw from x)",
                                150, "[deg]", x_range=self.window_range, x_axis_label="vehicle time [s]")
        fig.y_range = _range("window_attitude")
        for name in ANGLES:
            fig.line("t", name, source=self.attitude, color=AXIS_COLORS[name], line_width=1.4, legend_label=name)
        fig.legend.orientation, fig.legend.location = "horizontal", "top_left"
        fig.legend.label_text_font_size, fig.legend.background_fill_alpha = "8pt", 0.6
        return fig

    def _whole_run_figure(self) -> Any:
        from bokeh.models import RangeTool  # lazy: bokeh (~3 s to import), only when this runs

        fig = self._time_figure("the whole run: vehicle x, y, z and the reference (grey); the shaded box is the window",
                                150, "[m]", x_axis_label="vehicle time [s]")
        fig.toolbar_location = None
        for a in AXES3:
            fig.line("t", a, source=self.sources["reference"], color="#999999", line_width=1.0)
            fig.line("t", a, source=self.whole_vehicle, color=AXIS_COLORS[a], line_width=1.0, legend_label=a)
        fig.legend.orientation, fig.legend.location = "horizontal", "top_left"
        fig.legend.label_text_font_size, fig.legend.background_fill_alpha = "8pt", 0.6
        tool = RangeTool(x_range=self.window_range)
        tool.overlay.fill_color, tool.overlay.fill_alpha = "navy", 0.15
        fig.add_tools(tool)
        return fig

    def _box_figure(self, a: str, b: str) -> Any:
        from bokeh.models.annotations import Span  # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.plotting import figure  # lazy: bokeh (~3 s to import), only when this runs

        fig = figure(height=230, width=470, title=f"lab box, {a}-{b} ({'from above' if b == 'y' else 'side'})",
                     x_axis_label=f"{a} [m]", y_axis_label=f"{b} [m]", match_aspect=True,
                     tools="pan,wheel_zoom,reset,save")
        fig.quad(left="l", right="r", bottom="b", top="t", source=self.fence[(a, b)], fill_alpha=0.0,
                 line_color="red", line_width=1.5, legend_label="fence")
        fig.quad(left="l", right="r", bottom="b", top="t", source=self.inner[(a, b)], fill_alpha=0.0,
                 line_color="red", line_dash="dotted", legend_label="fence - margin")
        if b == "z":
            fig.add_layout(Span(location=0.0, dimension="width", line_color="saddlebrown", line_width=2))
        fig.line(a, b, source=self.plan, color=COLORS["reference"], line_width=1.2, legend_label="reference")
        fig.line(a, b, source=self.whole_vehicle, color=COLORS["vehicle"], line_width=1.0, alpha=0.7,
                 legend_label="vehicle")
        fig.line(a, b, source=self.sources["mocap"], color=COLORS["mocap"], line_width=1.0, alpha=0.7,
                 legend_label="mocap")
        fig.scatter(a, b, source=self.now, size=9, color=COLORS["vehicle"])
        fig.legend.label_text_font_size = "8pt"
        fig.legend.location = "top_left"
        fig.legend.background_fill_alpha = 0.6
        return fig

    def _draw_fence(self, session: dict[str, Any]) -> None:
        # only data and span locations change here: adding models to a live document is what costs (Bokeh
        # recomputes its model graph per addition), so every model exists from the start
        lo, hi, margin = session["fence"]["min"], session["fence"]["max"], session["fence"]["margin"]
        idx = {"x": 0, "y": 1, "z": 2}
        for (a, b), src in self.fence.items():
            i, j = idx[a], idx[b]
            src.data = {"l": [lo[i]], "r": [hi[i]], "b": [lo[j]], "t": [hi[j]]}
            self.inner[(a, b)].data = {"l": [lo[i] + margin], "r": [hi[i] - margin], "b": [lo[j] + margin],
                                       "t": [hi[j] - margin]}
        for k, (low, high) in enumerate(self.spans):
            low.location, high.location = lo[k], hi[k]
            low.visible = high.visible = True
        ref = session.get("reference") or []
        self.plan.data = {"x": [r[1] for r in ref], "y": [r[2] for r in ref], "z": [r[3] for r in ref]}
        self.fence_drawn = True

    def _stream(self) -> bool:
        """Stream what arrived since the last update into the sources; return whether anything did."""
        arrived = False
        for name, (topic, tkey, pkey) in SERIES.items():
            new = self.model.since(topic, self.read[name])
            if not new:
                continue
            self.read[name] += len(new)
            cols = _columns(new, tkey, pkey)
            if cols["t"]:
                arrived = True
                self.sources[name].stream(dict(cols), rollover=ROLLOVER)
            if name == "vehicle" and cols["t"]:
                self.now.data = {a: [cols[a][-1]] for a in AXES3}
                first = -(self.read[name] - len(new)) % WHOLE_EVERY  # keep every WHOLE_EVERY-th sample overall
                self.whole_vehicle.stream({k: v[first::WHOLE_EVERY] for k, v in cols.items()}, rollover=ROLLOVER)
        new = self.model.since("/vehicle/attitude", self.read_attitude)
        if new:
            self.read_attitude += len(new)
            self.attitude.stream(dict(_attitude_columns(new)), rollover=ROLLOVER)
            arrived = True
        return arrived

    def apply_window(self) -> None:
        """Show the last ``window`` seconds (0: the whole run) in the windowed figures, each y axis fitted to it."""
        window_s = float(self.window.value or 0.0)
        series = [self.sources[n].data for n in ("reference", "setpoint", "vehicle")]
        for axis, fig in zip(AXES3, self.axis_figs, strict=True):
            span = window_span(series, (axis,), window_s, MIN_PAD["m"])
            if span is not None:
                (self.window_range.start, self.window_range.end), (fig.y_range.start, fig.y_range.end) = span
        span = window_span([self.attitude.data], ANGLES, window_s, MIN_PAD["deg"])
        if span is not None:
            _, (self.attitude_fig.y_range.start, self.attitude_fig.y_range.end) = span

    def update(self) -> None:
        """Stream what arrived since the last update, follow it with the window, and refresh the texts."""
        session = self.model.session()
        if session is not None and not self.fence_drawn:
            self._draw_fence(session)
        if self._stream():  # the window follows new data; without any (a replay), it stays where the user put it
            self.apply_window()
        s = self.model.status()
        self.status.text = status_html(s, session)
        self.result.text = result_html(s)
        self.events.text = events_html(s)
        for axis, fig in zip(AXES3, self.axis_figs, strict=True):
            fig.title.text = axis_title(axis, s)
        self.updates += 1


def _range(name: str) -> Any:
    from bokeh.models import Range1d  # lazy: bokeh (~3 s to import), only when this runs

    return Range1d(start=-MIN_PAD["m"], end=MIN_PAD["m"], name=name)
