"""`--gains` in `hil fly`: the GAINS.toml gains written to the vehicle over PARAM_SET and read back, before preflight."""

from __future__ import annotations

from hil.observed_session import ObservedSession


class GainsSession(ObservedSession):
    """A session that writes ``gains`` (--gains) to the vehicle once connected, before preflight.

    PARAM_SET each; the vehicle's PARAM_VALUE echo is the read-back (``set_param``
    raises FlightAborted when it is missing or differs), all before anything arms.
    """

    gains: dict[str, float] = {}

    def _preflight(self) -> None:
        for name, value in self.gains.items():
            self.client.set_param(name, value)
        if self.gains:
            self.log(f"fly: {len(self.gains)} gains written to the vehicle and read back")
        super()._preflight()


def gains_of(path: str | None, controller: str) -> dict[str, float]:
    """Return the GAINS.toml gains of ``controller`` by vehicle parameter name ({} without a file)."""
    from hil.gains_file import load_gains

    gains = load_gains(path)
    return gains.model_gains(controller) if gains else {}
