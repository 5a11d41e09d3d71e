"""Live contingency sessions: a pose stream (a camera, a pose estimator) drives the vehicle as it arrives.

stream (the zenoh contract) -> feed (the subscriber) -> pipeline (gates, Kalman, prediction, placement)
-> rules (mirror, hover) -> session (the fly session's state machine with a live phase) -> record
(flight.csv at capture instants, latency.csv); replay_source is `hil pose replay`; run is `hil live`.
"""
