"""Baseline detectors beside the paper's, on the same observer and innovation (an extension:
the instrument that lets a user measure what passivity buys).

* **residual**: the plain two-sided residual test ``||r_k|| > r_bar_k``, with the bound
  r_bar_k of the passivity test (hil.core.design): the same no-false-alarm guarantee, and
  by Cauchy-Schwarz the passivity test fires only at ticks where this one fires too
  (x_hat' P H r > D + ||H' P x_hat|| r_bar implies ||r|| > r_bar).
* **chi2**: the chi-square test ``r_k' Sigma_r^-1 r_k > chi2_p(1 - alpha)`` of the residual
  detectors of the literature, with a statistical guarantee only: Sigma_r is the
  innovation's stationary covariance under a model in which the reading's error v (event
  error and sensor noise) is white, zero-mean, with per-component variance
  ``e_max^2 / (3 p)`` (the event error taken uniform within its bound) plus the sensor
  noise's and the quantisation's (q^2 / 12). The observer error then obeys
  eps_{k+1} = F eps_k - Hd v_k, so Sigma_eps = F Sigma_eps F' + Hd Sigma_v Hd' and
  Sigma_r = C Sigma_eps C' + Sigma_v; alpha = ALPHA per tick. The event error is not white
  (it is held between events), so this model is a reading, and the product counts the
  false alarms it raises instead of promising none.

Neither switches the controller (the paper's detector and the drift test do); both are
reported per attack window and per run (hil.report.metrics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.stats import chi2, truncnorm

from hil.core.noise import SensorNoise

Array = np.ndarray
#: the chi-square test's false-alarm probability per tick under its model (1e-7: one
#: expected false alarm in 2.8 hours at 1 kHz)
ALPHA = 1e-7


@dataclass(frozen=True)
class ChiSquare:
    """The chi-square test of one agent: Sigma_r^-1, the threshold and the model's terms."""

    inv: Array
    threshold: float
    sigma_r: Array
    var_v: float


def noise_variance(sensor: SensorNoise) -> float:
    """Per-component variance of the sensor's noise plus its quantisation."""
    v = sensor.quantum**2 / 12.0
    if sensor.kind == "uniform":
        v += sensor.bound**2 / 3.0
    elif sensor.kind == "gaussian":
        s = sensor.sigma if sensor.sigma is not None else sensor.bound / 3.0
        v += float(truncnorm.var(-sensor.bound / s, sensor.bound / s, scale=s))
    return v


def chi_square(F: Array, Hd: Array, C: Array, e_max: float, sensor: SensorNoise) -> ChiSquare:
    """The chi-square test of the module docstring."""
    p = C.shape[0]
    var_v = e_max**2 / (3.0 * p) + noise_variance(sensor)
    Sv = var_v * np.eye(p)
    Se = sla.solve_discrete_lyapunov(F, Hd @ Sv @ Hd.T)
    Sr = C @ Se @ C.T + Sv
    Sr = 0.5 * (Sr + Sr.T)
    return ChiSquare(np.linalg.inv(Sr), float(chi2.ppf(1.0 - ALPHA, p)), Sr, var_v)
