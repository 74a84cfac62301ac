"""Incidence-angle modifier (IAM) of the PV cells: losses beyond the cosine.

The direct beam on a cell is ``E = S (1 au / r)**2 f_disk f_lit cos(aoi)``
(:mod:`lusee_sim.irradiance`). The coverglass reflects more, and the cell stack
absorbs differently, at grazing incidence, so the light that reaches the
junctions is ``E_eff = IAM(aoi) E``. :func:`iam` returns that factor,
*relative to the cosine* (1 at normal incidence, 0 at 90 deg), from either

* ``"measured"`` (the default): the LuSEE team's measurement of its own
  panels against the pure cosine, 0.956 at 70 deg, 0.833 at 80 deg and
  0.68 at 85 deg incidence (design brief, Sun facts), completed with
  anchors at 0-60 deg and 90 deg (see :data:`MEASURED_AOI_DEG`), interpolated
  by a monotone cubic (PCHIP, Fritsch and Carlson 1980 [1]_);
* one of pvlib's models [2]_: ``"physical"`` (Fresnel + Beer-Lambert, De Soto
  et al. 2006), ``"ashrae"``, ``"martin_ruiz"`` (the IEC 61853-2 model,
  Martin and Ruiz 2001 [3]_), ``"schlick"`` and ``"interp"`` (a user table);
  keyword parameters are passed through to ``pvlib.iam.<model>``;
* ``"cosine"``: 1 everywhere (no loss beyond the cosine, the toolkit's
  behaviour before this module).

Why ``"measured"`` is the default: it is the only curve measured on these
panels (AR-coated coverglass on 3G30-class CICs). pvlib's defaults are fitted
to terrestrial modules under thick front glass and predict much larger losses
here: 0.86 (physical), 0.88 (martin_ruiz) and 0.90 (ashrae) at 70 deg, where
the panels measured 0.956; at 85 deg they give 0.40-0.48 against 0.68. The
side panels see the sun at 60-90 deg for much of the morning and evening, so
the choice moves the dawn and dusk energy by tens of per cent of what is
collected there.

Anchor points of the measured table
-----------------------------------
The measurement gives three points. The anchors below 70 deg come from the
Martin-Ruiz model (pvlib's ``martin_ruiz``) least-squares fitted to the three
measured points, ``a_r = 0.0839``: 1.000 at 0 and 30 deg, 0.9995 at 50 deg,
0.997 at 60 deg (rounded), i.e. essentially no loss below 60 deg, as expected
of an AR-coated coverglass whose Fresnel reflectance is nearly flat there. At
90 deg the modifier is 0 by definition (grazing light does not enter). PCHIP
through these points is monotone (no overshoot), reproduces every node
exactly, and is C1; between 85 and 90 deg it falls from 0.68 to 0, where
``IAM x cos`` is below 0.06 anyway.

References
----------
.. [1] Fritsch, F. N. and Carlson, R. E. (1980), "Monotone piecewise cubic
   interpolation", SIAM J. Numer. Anal. 17(2), 238-246.
   https://doi.org/10.1137/0717021
.. [2] Holmgren, W. F., Hansen, C. W., Mikofski, M. A. (2018), "pvlib python:
   a python package for modeling solar energy systems", J. Open Source
   Softw. 3(29), 884. https://doi.org/10.21105/joss.00884
.. [3] Martin, N. and Ruiz, J. M. (2001), "Calculation of the PV modules
   angular losses under field conditions by means of an analytical model",
   Sol. Energy Mater. Sol. Cells 70, 25-38.
   https://doi.org/10.1016/S0927-0248(00)00408-6
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "DEFAULT_IAM_MODEL",
    "IAM_MODELS",
    "MEASURED_AOI_DEG",
    "MEASURED_IAM",
    "aoi_deg_from_cos",
    "iam",
    "measured_iam",
]

#: Incidence angles of the built-in measured table [deg]. 70, 80 and 85 deg are
#: the team's measurements; 0-60 deg are Martin-Ruiz anchors fitted to them; 90
#: deg is the definition (no light enters at grazing incidence).
MEASURED_AOI_DEG: tuple[float, ...] = (0.0, 30.0, 50.0, 60.0, 70.0, 80.0, 85.0, 90.0)

#: Modifier relative to the cosine at :data:`MEASURED_AOI_DEG` [-].
MEASURED_IAM: tuple[float, ...] = (1.0, 1.0, 0.9995, 0.997, 0.956, 0.833, 0.68, 0.0)

#: The default model (see the module notes for the reason).
DEFAULT_IAM_MODEL: str = "measured"

#: Models :func:`iam` accepts; all but ``measured`` and ``cosine`` are pvlib's.
IAM_MODELS: tuple[str, ...] = (
    "measured",
    "cosine",
    "physical",
    "ashrae",
    "martin_ruiz",
    "schlick",
    "interp",
)

_PVLIB_MODELS = ("physical", "ashrae", "martin_ruiz", "schlick", "interp")


def _aoi(aoi_deg: ArrayLike) -> NDArray[np.float64]:
    try:
        a = np.asarray(aoi_deg, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected numbers: {exc}", field="aoi_deg") from exc
    if not np.all(np.isfinite(a)) or np.any((a < 0.0) | (a > 180.0)):
        raise InputError("expected finite incidence angles in [0, 180] deg", field="aoi_deg")
    return a


def _check_table(aoi_ref: NDArray[np.float64], iam_ref: NDArray[np.float64]) -> None:
    if aoi_ref.ndim != 1 or aoi_ref.shape != iam_ref.shape or aoi_ref.size < 2:
        raise InputError(
            "expected two 1-D arrays of equal length >= 2 (angles, modifiers)", field="aoi_ref_deg"
        )
    if not (np.all(np.isfinite(aoi_ref)) and np.all(np.diff(aoi_ref) > 0.0)):
        raise InputError("angles must be finite and strictly increasing", field="aoi_ref_deg")
    if aoi_ref[0] != 0.0 or aoi_ref[-1] != 90.0:
        raise InputError("angles must run from 0 to 90 deg", field="aoi_ref_deg")
    if not np.all(np.isfinite(iam_ref)) or np.any((iam_ref < 0.0) | (iam_ref > 1.0)):
        raise InputError("modifiers must be in [0, 1]", field="iam_ref")
    if np.any(np.diff(iam_ref) > 0.0):
        raise InputError("modifiers must not increase with the angle", field="iam_ref")


def measured_iam(
    aoi_deg: ArrayLike,
    aoi_ref_deg: ArrayLike = MEASURED_AOI_DEG,
    iam_ref: ArrayLike = MEASURED_IAM,
) -> NDArray[np.float64]:
    """Incidence-angle modifier from a measured table, monotone cubic (PCHIP).

    Parameters
    ----------
    aoi_deg : (...) float [deg]
        Angle of incidence, in [0, 180]; 0 beyond 90 deg.
    aoi_ref_deg : (k,) float [deg]
        Table angles, strictly increasing from 0 to 90 deg. Default
        :data:`MEASURED_AOI_DEG`.
    iam_ref : (k,) float [-]
        Modifiers relative to the cosine at ``aoi_ref_deg``, in [0, 1] and
        non-increasing. Default :data:`MEASURED_IAM`.

    Returns
    -------
    (...) float [-]
        Same shape as ``aoi_deg``; exact at the nodes, monotone between them.

    Raises
    ------
    InputError
        For angles outside [0, 180] or a bad table.
    """
    from scipy.interpolate import PchipInterpolator

    a = _aoi(aoi_deg)
    x = np.asarray(aoi_ref_deg, dtype=float)
    y = np.asarray(iam_ref, dtype=float)
    _check_table(x, y)
    out = PchipInterpolator(x, y, extrapolate=False)(np.minimum(a, 90.0))
    out = np.where(a >= 90.0, 0.0, out)
    return np.clip(out, 0.0, 1.0)


def iam(aoi_deg: ArrayLike, model: str = DEFAULT_IAM_MODEL, **params: Any) -> NDArray[np.float64]:
    """Incidence-angle modifier relative to the cosine, by model name.

    Multiply the cosine-law (plane-of-array) direct irradiance by it:
    ``E_eff = iam(aoi_deg) * E``.

    Parameters
    ----------
    aoi_deg : (n_t, n_cells) or (...) float [deg]
        Angle between the sun direction and the cell normal, in [0, 180]
        (``np.degrees(np.arccos(cos_incidence))``, see
        :func:`aoi_deg_from_cos`). Beyond 90 deg the result is 0.
    model : str
        One of :data:`IAM_MODELS`; default ``"measured"``.
    **params
        Model parameters: for ``"measured"`` the table ``aoi_ref_deg`` and
        ``iam_ref`` (:func:`measured_iam`); for pvlib's models the keyword
        arguments of ``pvlib.iam.<model>`` (``n``, ``K``, ``L`` for
        ``physical``; ``b`` for ``ashrae``; ``a_r`` for ``martin_ruiz``;
        ``theta_ref``, ``iam_ref``, ``method`` for ``interp``); none for
        ``"cosine"`` and ``"schlick"``.

    Returns
    -------
    (...) float [-]
        Same shape as ``aoi_deg``, in [0, 1] for the built-in models (pvlib's
        ``interp`` with ``normalize=False`` may exceed 1 if the table does).

    Raises
    ------
    InputError
        For an unknown model (field ``model``), bad angles or parameters
        pvlib refuses (field ``model``, with pvlib's message).

    Notes
    -----
    pvlib is imported only for its own models; ``"measured"`` and
    ``"cosine"`` need numpy and scipy only.
    """
    if model not in IAM_MODELS:
        raise InputError(
            f"unknown IAM model {model!r}; expected one of {IAM_MODELS}", field="model"
        )
    a = _aoi(aoi_deg)
    if model == "measured":
        return measured_iam(a, **params)
    if model == "cosine":
        if params:
            raise InputError(f"model 'cosine' takes no parameters, got {sorted(params)}",
                             field="model")  # fmt: skip
        return np.where(a >= 90.0, 0.0, 1.0)
    import pvlib.iam

    fn = getattr(pvlib.iam, model)
    try:
        out = fn(a, **params)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"pvlib.iam.{model} refused the parameters: {exc}", field="model"
        ) from exc
    out = np.asarray(out, dtype=float).reshape(a.shape)
    return np.where(a >= 90.0, 0.0, np.nan_to_num(out, nan=0.0))


def aoi_deg_from_cos(cos_incidence: ArrayLike) -> NDArray[np.float64]:
    """Angle of incidence [deg] from its cosine (clipped to [-1, 1]).

    Parameters
    ----------
    cos_incidence : (...) float
        E.g. the shading table's ``cos_incidence`` (n_t, n_cells).

    Returns
    -------
    (...) float [deg], in [0, 180].
    """
    c = np.asarray(cos_incidence, dtype=float)
    if not np.all(np.isfinite(c)):
        raise InputError("expected finite cosines", field="cos_incidence")
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
