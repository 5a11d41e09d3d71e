"""The Bokeh document of the view: built once per browser page, fed from a ViewModel every UPDATE_MS.

    left:  x, y, z against the vehicle clock: the placed reference (what the
           infant did), the setpoint sent (the feasible reference, after the
           guard's shaping), the vehicle's own position; the fence faces as
           dashed lines; the title carries the error and lag so far.
    right: the session's state (phase, mode, armed, link and mocap health,
           failsafes), the lab box from above and from the side with the
           fence, its margin and the floor, and the latest events.

Every data source has a ``name`` (reference, setpoint, vehicle, mocap,
plan), so a script or a test can read the page's state through BokehJS
(``Bokeh.documents[0].get_model_by_name("vehicle").data``).
"""

from __future__ import annotations

import html
from typing import Any

from hil.view.model import AXES3, Status, ViewModel

UPDATE_MS = 400  # ms between pulls from the model (a browser redraws five plots each time)
ROLLOVER = 50_000  # points kept per source (about 16 min of 50 Hz telemetry)
COLORS = {"reference": "#222222", "setpoint": "#ff7f0e", "vehicle": "#1f77b4", "mocap": "#2ca02c"}
LABELS = {"reference": "reference (ankle, placed)", "setpoint": "setpoint sent (feasible reference)",
          "vehicle": "vehicle (its estimate)", "mocap": "mocap (bridge state)"}
SERIES = {  # source name -> (topic, time field, position field)
    "reference": ("/flight", "t_session", "ref"),
    "setpoint": ("/setpoint", "t", "pos"),
    "vehicle": ("/vehicle/local_position", "t", "pos"),
    "mocap": ("/mocap/state", "t", "pos"),
}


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


def _num(v: float | None, fmt: str, unit: str = "") -> str:
    return "n/a" if v is None else f"{format(v, fmt)}{unit}"


def status_html(s: Status, session: dict[str, Any] | None) -> str:
    """Return the status panel's HTML (escaped text only, no script)."""
    e = html.escape
    head = (f"<b>{e(session['trajectory'])}</b> - {e(session['controller'])} ({e(session['mode'])}), "
            f"{e(session['vehicle'])}<br>") if session else ""
    hb_ok = s.heartbeat_age_s is not None and s.heartbeat_age_s < 1.5
    colour = "green" if hb_ok else "red"
    link = f"<span style='color:{colour}'>heartbeat {_num(s.heartbeat_age_s, '.1f', ' s')} ago</span>"
    if s.mocap_age_s is None:
        mocap = "mocap: none (vehicle estimate)"
    else:
        mocap_ok = s.mocap_age_s < 0.5
        mocap = (f"<span style='color:{'green' if mocap_ok else 'red'}'>mocap {_num(s.mocap_age_s, '.2f', ' s')} ago,"
                 f" {s.mocap_hz:.0f} Hz</span>")
    vision = {None: "?", True: "healthy", False: "<span style='color:red'>unhealthy</span>"}[s.vision_ok]
    fs = ("<span style='color:red'><b>failsafe:</b> " + e(s.failsafes[-1]) + "</span>") if s.failsafes \
        else "failsafe: none"
    ended = f"<br><b>{e(s.ended)}</b>" if s.ended else ""
    return (f"{head}phase: <b>{e(s.phase or 'waiting')}</b><br>"
            f"mode {e(s.mode)}, {'<b>ARMED</b>' if s.armed else 'disarmed'}, landed state {s.landed_state}<br>"
            f"link: {link}, telemetry {s.rx_hz:.0f} Hz<br>{mocap}; vision position {vision}<br>"
            f"{fs}<br>rows scored: {s.rows}{ended}")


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


class Page:
    """One browser page: its Bokeh models and the read position in the model."""

    def __init__(self, doc: Any, model: ViewModel) -> None:
        from bokeh.models import ColumnDataSource  # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.models.widgets import Div  # lazy: bokeh (~3 s to import), only when this runs

        self.model = model
        self.sources = {name: ColumnDataSource(data={"t": [], "x": [], "y": [], "z": []}, name=name)
                        for name in SERIES}
        self.plan = ColumnDataSource(data={"x": [], "y": [], "z": []}, name="plan")
        self.now = ColumnDataSource(data={"x": [], "y": [], "z": []}, name="vehicle_now")
        self.read = {name: 0 for name in SERIES}
        self.status = Div(text="waiting for the session...", width=430, name="status")
        self.events = Div(text="", width=430, name="events")
        box: dict[str, list[float]] = {"l": [], "r": [], "b": [], "t": []}
        self.fence = {k: ColumnDataSource(data=dict(box)) for k in (("x", "y"), ("x", "z"))}
        self.inner = {k: ColumnDataSource(data=dict(box)) for k in (("x", "y"), ("x", "z"))}
        self.spans: list[tuple[Any, Any]] = []  # per axis figure: the fence's low and high face
        self.axis_figs: list[Any] = []
        for a in AXES3:  # one shared time axis: zooming one zooms all
            self.axis_figs.append(self._axis_figure(a, self.axis_figs[0].x_range if self.axis_figs else None))
        self.top, self.side = self._box_figure("x", "y"), self._box_figure("x", "z")
        self.fence_drawn = False
        self.update()  # before the models join the document: filling them there is cheap
        doc.add_root(self._layout())
        doc.title = "kickflight live view"
        doc.add_periodic_callback(self.update, UPDATE_MS)

    def _layout(self) -> Any:
        from bokeh.layouts import column, row  # lazy: bokeh (~3 s to import), only when this runs

        return row(column(*self.axis_figs), column(self.status, self.top, self.side, self.events))

    def _axis_figure(self, axis: str, x_range: Any) -> Any:
        from bokeh.models.annotations import Legend, Span  # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.plotting import figure  # lazy: bokeh (~3 s to import), only when this runs

        fig = figure(height=230, width=760, title=f"{axis}", x_axis_label="vehicle time [s]",
                     y_axis_label=f"{axis} [m]", tools="pan,wheel_zoom,box_zoom,reset,save",
                     **({"x_range": x_range} if x_range is not None else {}))
        items: list[tuple[str, list[Any]]] = []  # Any: bokeh types GlyphRenderer invariant in its glyph (Line)
        for name in ("reference", "setpoint", "vehicle"):
            dash = "dashed" if name == "setpoint" else "solid"
            r = fig.line("t", axis, source=self.sources[name], color=COLORS[name], line_width=1.6, line_dash=dash)
            items.append((LABELS[name], [r]))
        fig.add_layout(Legend(items=items, location="top_left", label_text_font_size="8pt"), "right")
        def new_span() -> Span:
            return Span(location=0.0, dimension="width", line_color="red", line_dash="dashed", line_width=1,
                        visible=False)

        faces = (new_span(), new_span())
        for face in faces:
            fig.add_layout(face)
        self.spans.append(faces)
        return fig

    def _box_figure(self, a: str, b: str) -> Any:
        from bokeh.models.annotations import Span  # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.plotting import figure  # lazy: bokeh (~3 s to import), only when this runs

        fig = figure(height=260, width=430, title=f"lab box, {a}-{b} ({'from above' if b == 'y' else 'side'})",
                     x_axis_label=f"{a} [m]", y_axis_label=f"{b} [m]", match_aspect=True,
                     tools="pan,wheel_zoom,reset,save")
        fig.quad(left="l", right="r", bottom="b", top="t", source=self.fence[(a, b)], fill_alpha=0.0,
                 line_color="red", line_width=1.5, legend_label="fence")
        fig.quad(left="l", right="r", bottom="b", top="t", source=self.inner[(a, b)], fill_alpha=0.0,
                 line_color="red", line_dash="dotted", legend_label="fence - margin")
        if b == "z":
            fig.add_layout(Span(location=0.0, dimension="width", line_color="saddlebrown", line_width=2))
        fig.line(a, b, source=self.plan, color=COLORS["reference"], line_width=1.2, legend_label="reference")
        fig.line(a, b, source=self.sources["vehicle"], color=COLORS["vehicle"], line_width=1.0, alpha=0.7,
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

    def update(self) -> None:
        """Stream what arrived since the last update, and refresh the texts."""
        session = self.model.session()
        if session is not None and not self.fence_drawn:
            self._draw_fence(session)
        for name, (topic, tkey, pkey) in SERIES.items():
            new = self.model.since(topic, self.read[name])
            if not new:
                continue
            self.read[name] += len(new)
            cols = _columns(new, tkey, pkey)
            if cols["t"]:
                self.sources[name].stream(dict(cols), rollover=ROLLOVER)
            if name == "vehicle" and cols["t"]:
                self.now.data = {a: [cols[a][-1]] for a in AXES3}
        s = self.model.status()
        self.status.text = status_html(s, session)
        self.events.text = events_html(s)
        for axis, fig in zip(AXES3, self.axis_figs, strict=True):
            fig.title.text = axis_title(axis, s)
