"""A plain-data description of a config's strip model (for ``ocsw model`` and summaries)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from ..config import Config, load_config
from .response import build_model, response_matrices


def describe_model(config: Config | str | Path, kind: str | None = None, n_freqs: int = 6) -> dict[str, Any]:
    """Frequencies, D, M, cond(D) and the paper estimator's force weights, as JSON-able data.

    Parameters
    ----------
    config : Config or path
    kind : {"fe", "paper"}, optional
        Overrides ``[model] kind``.
    n_freqs : int
        How many natural frequencies to list (rigid heave and pitch first).
    """
    cfg = config if isinstance(config, Config) else load_config(config)
    if kind is not None:
        new_model = dataclasses.replace(cfg.model, kind=kind)
        new_model._validate(f"{cfg.source} --kind")
        cfg = dataclasses.replace(cfg, model=new_model)
    model = build_model(cfg)
    rm = response_matrices(model, cfg.sensors.laser_x_m)
    freqs = model.frequencies_hz[:n_freqs]
    names = ["heave", "pitch"] + [f"bending {i}" for i in range(1, len(freqs) - 1)]
    return {
        "config": cfg.source,
        "kind": cfg.model.kind,
        "slider": dataclasses.asdict(cfg.slider),
        "mode_names": names,
        "frequencies_hz": [float(f) for f in freqs],
        "laser_x_m": rm.laser_x_m.tolist(),
        "D_m_per_N": rm.D_m_per_N.tolist(),
        "M_N_per_m": rm.M_N_per_m.tolist(),
        "cond_D": rm.cond,
        "pseudo_inverse": rm.pseudo_inverse,
        "force_weights_N_per_m": rm.force_weights_N_per_m.tolist(),
        "noise_gain_N_per_um": rm.noise_gain_N_per_um,
    }
