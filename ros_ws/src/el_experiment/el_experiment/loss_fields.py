"""The scenario's ``loss`` block: loss emulated in the reference run (el_core.delay.LinkLoss),
checked with one-line errors naming the field."""
from __future__ import annotations

from typing import Any

from el_core.delay import NO_LOSS, LinkLoss
from el_experiment.fields import Fields


def parse_loss(c: Fields, spec: Any) -> LinkLoss:
    """``loss: {percent: P, seed: S}``: each sample of step k >= 1 lost on each link with
    probability P / 100 (P in [0, 100)), the receiver holding the last it got; the draws seeded
    by S (default 0). None: no loss."""
    if spec is None:
        return NO_LOSS
    d = c.mapping(spec, "loss", {"percent", "seed"}, {"percent"})
    percent = c.bounded(d["percent"], "loss.percent", 0.0, 100.0)
    if percent >= 100.0:
        raise c.fail("loss.percent", "must be below 100 (every sample lost is no network)")
    return LinkLoss(percent, c.integer(d.get("seed", 0), "loss.seed", 0))
