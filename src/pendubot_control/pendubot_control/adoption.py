"""The model adaptation's jobs for the controller (pure; no ROS): record the swing, fit
theta1..theta5 (with model_adapt_friction, the joints' friction too) to it
(``adaptation.ModelAdapter``), in balance the joints' friction alone (model_adapt_balance),
design on a wanted fit and hand the build over to be installed.

``offload``: None = the fit and the design run inside the step that makes them due (the
pure simulation); or a callable ``offload(fn, *args) -> job`` with ``done()`` and
``result()`` (the node's ``worker.Worker.submit``: another process): the fit and then the
design on it are two jobs (``adaptation.fit_job``, ``design_job``), and a later step adopts
the result. A build is adopted only if the configuration it was made from is still the one
in use.
"""
from __future__ import annotations

from typing import Callable

from .adaptation import ModelAdapter, fit_job


def design_job(build: Callable, model, old):
    """The build on a fitted ``model`` as a job for another process: (built, '') or (None,
    why the design failed)."""
    try:
        return build(model, old.cfg, old), ""
    except ValueError as exc:
        return None, f"design on the fit failed: {exc}"


class Adoption:
    """``build(model, cfg, old) -> built`` (ValueError if the design fails), ``current()``
    -> the built in use, ``adopt(fit, old, built)`` installs an adopted build."""

    def __init__(self, plant, build: Callable, current: Callable, adopt: Callable):
        self.plant = plant               # the parameter file's
        self.adapter = ModelAdapter(plant)
        self.offload = None
        self.job = None                  # (job, kind 'fit' | 'design', old, fit)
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
        if self.job is not None:
            job, kind, old, fit = self.job
            if not job.done():
                return
            self.job = None
            try:
                result = job.result()
            except Exception as exc:  # noqa: BLE001 - a failed job changes nothing
                why = f"{type(exc).__name__}: {exc}"
                if kind == "fit":  # (the fit counts as made: in process it would have)
                    ad.count(None, f"fit failed: {why}")
                else:
                    ad.rejected += 1
                    ad.last_reason = f"design on the fit failed: {why}"
                return
            if kind == "fit":
                self._after_fit(ad.count(*result), old, self._offload_design)
            else:
                self._designed(fit, old, *result)
        elif (mode == "swingup" or (mode == "balance" and self.in_balance)) and ad.due(ts):
            old = self._current()
            m = old.model
            args = (ad.snapshot(), m.theta, (m.fv, m.fc), mode == "balance")
            if self.offload is None:
                self._after_fit(ad.fit(*args), old, self._design_now)
            else:
                self.job = (self.offload(fit_job, ad.fitter(), *args), "fit", old, None)

    def _after_fit(self, fit, old, design: Callable) -> None:
        """A finished fit: ``design(fit, old)`` if it is wanted, else the outcome 'nothing
        adopted'."""
        if (fit is not None and fit.change > old.cfg.model_adapt_threshold
                and old is self._current()):
            design(fit, old)
        else:
            self._outcome(fit, old, None)

    def _model(self, fit):
        return fit.plant(self.plant).replace(name=f"{self.plant.name}[adapted]")

    def _design_now(self, fit, old) -> None:
        self._designed(fit, old, *design_job(self._build, self._model(fit), old))

    def _designed(self, fit, old, nb, reason: str) -> None:
        """A design's result (``design_job``'s: the build, or None and why not)."""
        if nb is None:
            self.adapter.rejected += 1
            self.adapter.last_reason = reason
        self._outcome(fit, old, nb)

    def _offload_design(self, fit, old) -> None:
        self.job = (self.offload(design_job, self._build, self._model(fit), old), "design",
                    old, fit)

    def _outcome(self, fit, old, nb) -> None:
        adopted = nb is not None and old is self._current()  # (else the configuration changed)
        self.adapter.outcome(adopted)
        if adopted:
            self._adopt(fit, old, nb)
