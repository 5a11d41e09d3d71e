"""The live view of a fly session in the browser (`hil fly --view`) and its replay (`hil view DIR`).

    model.py   ViewModel: a hil.fly.tap sink keeping every record, and the figures derived from them
    page.py    the Bokeh document: per-axis reference/setpoint/vehicle, lab box with the fence, status
    server.py  a Bokeh server on 127.0.0.1:P in a background thread (at most MAX_PAGES pages); replay of a run
               directory
    live.py    the live view of `hil fly --view` in a process of its own, fed the session's records through a pipe

Built on Bokeh's server (plots and their live updates are Bokeh models kept
in sync over its websocket), so there is no front-end code of our own.
"""
