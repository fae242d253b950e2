"""The model adaptation's jobs for the controller (pure; no ROS): record the swing, fit
theta1..theta5 (with model_adapt_friction, the joints' friction too) to it
(``adaptation.ModelAdapter``), in balance the joints' friction alone (model_adapt_balance),
design on a wanted fit and hand the build over to be installed.

``offload``: None = the fit and the design run inside the step that makes them due (the
pure simulation); or a callable ``offload(fn, *args) -> Future`` (the node runs each after
a step has published): the fit and then the design on it are two jobs, and a later step
adopts the result. A build is adopted only if the configuration it was made from is still
the one in use.
"""
from __future__ import annotations

from typing import Callable

from .adaptation import ModelAdapter


class Adoption:
    """``build(model, cfg, old) -> built`` (ValueError if the design fails), ``current()``
    -> the built in use, ``adopt(fit, old, built)`` installs an adopted build."""

    def __init__(self, plant, build: Callable, current: Callable, adopt: Callable):
        self.plant = plant               # the parameter file's
        self.adapter = ModelAdapter(plant)
        self.offload = None
        self.job = None
        self._build, self._current, self._adopt = build, current, adopt

    def configure(self, cfg) -> None:
        self.adapter.configure(cfg.model_adapt_after, cfg.model_adapt_period,
                               cfg.model_adapt_bound, cfg.model_adapt_friction)
        self.in_balance = cfg.model_adapt_balance

    def cancel(self) -> None:
        """Drop a job still running (it was made from another configuration or model)."""
        self.job = None

    def sample(self, ts: float, q, u: float, mode: str) -> None:
        """Record the sample (u: the input in force at ts); start a fit that is due in a
        swing-up, or in balance a fit of the friction alone (model_adapt_balance), take a
        finished job on."""
        ad = self.adapter
        ad.push(ts, q[0], q[1], u)
        job = self.job
        if job is not None:
            if not job.done():
                return
            self.job = None
            try:
                result = job.result()
            except Exception as exc:  # noqa: BLE001 - a failed fit changes nothing
                ad.rejected += 1
                ad.last_reason = f"fit failed: {type(exc).__name__}: {exc}"
                return
            if len(result) == 2:  # a fit: the design on it is the second job
                self._after_fit(*result, lambda *a: self.offload(self._design, *a))
            else:
                self._outcome(*result)
        elif (mode == "swingup" or (mode == "balance" and self.in_balance)) and ad.due(ts):
            args = (ad.snapshot(), self._current(), mode == "balance")
            if self.offload is None:
                self._after_fit(*self._fit(*args), lambda *a: self._outcome(*self._design(*a)))
            else:
                # two jobs (fit, then the design): the node runs each after a step, so that
                # no gap between steps holds the two together
                self.job = self.offload(self._fit, *args)

    def _after_fit(self, fit, old, design) -> None:
        """A finished fit: ``design(fit, old)`` (now, or as the second job; it returns the
        job or None) if it is wanted, else the outcome 'nothing adopted'."""
        if (fit is not None and fit.change > old.cfg.model_adapt_threshold
                and old is self._current()):
            self.job = design(fit, old)
        else:
            self._outcome(fit, old, None)

    def _fit(self, record, old, friction_only: bool = False):
        """The fit (reads ``old``; changes nothing but the adapter's counters)."""
        m = old.model
        return self.adapter.fit(record, m.theta, (m.fv, m.fc), friction_only), old

    def _design(self, fit, old):
        """The build on the fitted model (reads ``old``; changes nothing in use)."""
        model = fit.plant(self.plant).replace(name=f"{self.plant.name}[adapted]")
        try:
            nb = self._build(model, old.cfg, old)
        except ValueError as exc:
            self.adapter.last_reason = f"design on the fit failed: {exc}"
            self.adapter.rejected += 1
            return fit, old, None
        return fit, old, nb

    def _outcome(self, fit, old, nb) -> None:
        adopted = nb is not None and old is self._current()  # (else the configuration changed)
        self.adapter.outcome(adopted)
        if adopted:
            self._adopt(fit, old, nb)
