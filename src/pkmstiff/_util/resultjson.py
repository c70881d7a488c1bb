"""The JSON documents of the stiffness results: the contract of ``docs/json-output.md``.

One place builds them for ``pkmstiff analyze --json`` and for the results' own ``to_dict()`` and
``save(path)`` (:class:`pkmstiff.stiffness.StiffnessResult`,
:class:`pkmstiff.loaded.LoadedResult`), so that a notebook and the command line write the same
keys and the same numbers. The results are read by their attributes only (nothing above
``_util`` is imported here).

A document is for one posture. A batch of postures gives ``{"batch_shape": [...], "postures":
[document, ...]}``: one document per posture, in the flat (C) order of the batch, the order of
the results' flat indices.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError, PkmstiffError, SingularStiffnessError
from .jsonconv import jsonable

__all__ = ["analysis_document", "loaded_document", "loaded_compliances", "stiffness_to_dict", "loaded_to_dict",
           "dumps", "save_document"]


# -- one posture -----------------------------------------------------------------------------------
def analysis_document(robot, posture, result, index: int = 0, loaded=None,
                      compliances=None) -> dict:
    """The unloaded analysis of posture ``index`` as the JSON-ready ``analyze --json`` document.

    Parameters
    ----------
    robot : Robot
        Gives ``name``, ``units`` and the chains (their names, actuated and passive columns).
    posture : Posture
        ``position`` and ``rotation`` (N, 3) (length unit; rotation vector in rad, world frame)
        and the chains' ``variables`` (N, n_vars).
    result : StiffnessResult
        Of ``posture``; its arrays have the batch shape in front, its chains the flat axis N.
    index : int
        Flat posture index, 0 <= index < N.
    loaded : LoadedResult, optional
        The loaded mode at the same postures: its document of posture ``index`` becomes the key
        ``"loaded"`` (:func:`loaded_document`).
    compliances : list, optional
        :func:`loaded_compliances` of ``loaded`` (computed if not given).

    Returns
    -------
    dict
        ``robot``, ``units``, ``pose``, ``stiffness`` (6, 6), ``compliance`` (6, 6) or None,
        ``rank``, ``unconstrained`` (k, 6), ``chains`` (with ``internal_wrench`` (6,) and
        ``springs`` (their deflections theta_0) for a preloaded posture) [, ``loaded``]: lists,
        Python numbers and None only (non-finite numbers as None).
    """
    singular = bool(np.ravel(result.singular)[index])
    doc = jsonable({
        "robot": robot.name,
        "units": dict(robot.units),
        "pose": {"position": posture.position[index], "rotation": posture.rotation[index]},
        "stiffness": _flat(result.stiffness, (6, 6))[index],
        "compliance": None if singular else _flat(result._compliance, (6, 6))[index],
        "rank": np.ravel(result.rank)[index],
        "unconstrained": result.unconstrained[index] if singular else [],
        "chains": [
            {"name": chain.name,
             "actuated": x[index, chain.actuated],
             "passive": x[index, chain.passive],
             "stiffness": cs.stiffness[index]}
            for chain, x, cs in zip(robot.chains, posture.variables, result.chains)
        ],
    })
    internal = getattr(posture, "internal", None)
    if internal is not None:                  # an assembled (preloaded) state: its forces
        for entry, chain, x, w in zip(doc["chains"], robot.chains, posture.variables, internal):
            entry["internal_wrench"] = jsonable(w[index])
            entry["springs"] = jsonable(x[index, chain.theta])
    if loaded is not None:
        doc["loaded"] = loaded_document(loaded, index, compliances)
    return doc


def loaded_document(loaded, index: int = 0, compliances=None) -> dict:
    """The loaded mode of posture ``index`` as the JSON-ready ``"loaded"`` object of
    ``analyze --json``.

    Parameters
    ----------
    loaded : LoadedResult
        Arrays with the batch shape in front (its chains: the flat axis N).
    index : int
        Flat posture index, 0 <= index < N.
    compliances : list, optional
        :func:`loaded_compliances` of ``loaded`` (computed here if not given).

    Returns
    -------
    dict
        ``displacement`` (6,), ``wrench`` (6,), ``stiffness`` (6, 6), ``compliance`` (6, 6) or
        None, ``stable``, ``method``, ``iterations``, ``residual``, ``min_eigenvalue``,
        ``weakest_direction`` (6,), ``chains`` [, ``curve``] [, ``gravity`` (3,)]
        [, ``link_segments``].
    """
    if compliances is None:
        compliances = loaded_compliances(loaded)
    doc = {
        "displacement": _flat(loaded.displacement, (6,))[index],
        "wrench": _flat(loaded.wrench, (6,))[index],
        "stiffness": _flat(loaded.stiffness, (6, 6))[index],
        "compliance": compliances[index],
        "stable": np.ravel(loaded.stable)[index],
        "method": loaded.method,
        "iterations": np.ravel(loaded.iterations)[index],
        "residual": np.ravel(loaded.residual)[index],
        "min_eigenvalue": np.ravel(loaded.min_eigenvalue)[index],
        "weakest_direction": _flat(loaded.weakest_direction, (6,))[index],
        "chains": [
            {"name": c.name,
             "wrench": c.wrench[index],
             "passive": c.passive[index],
             "springs": c.springs[index],
             "iterations": c.iterations[index]}
            for c in loaded.chains
        ],
    }
    if loaded.curve is not None:
        doc["curve"] = [{"load_factor": s.load_factor, "wrench": _flat(s.wrench, (6,))[index],
                         "displacement": _flat(s.displacement, (6,))[index],
                         "stable": np.ravel(s.stable)[index]}
                        for s in loaded.curve]
    if getattr(loaded, "gravity", None) is not None:
        doc["gravity"] = loaded.gravity
    disc = loaded.discretisation
    if disc is not None:
        doc["link_segments"] = {"segments": disc.segments,
                                "estimated_error": disc.estimated_error,
                                "tolerance": disc.tolerance,
                                "history": [[n, e] for n, _, e in disc.history]}
    return jsonable(doc)


def loaded_compliances(loaded) -> list:
    """The loaded compliance (K^F)^-1 of each posture, flat order: (6, 6) arrays (length/force,
    rad/(force length), world frame at the tool point), None where K^F is singular.

    ``loaded.compliance`` where no posture is singular; else the same scaled solve posture by
    posture (the same bits: one 6 x 6 LAPACK solve each), None at the singular ones."""
    try:
        return list(_flat(loaded.compliance, (6, 6)))
    except SingularStiffnessError as exc:
        bad = set(np.ravel(exc.indices).tolist()) if exc.indices is not None else None
    K = _flat(loaded.stiffness, (6, 6))
    L = loaded.length_scale
    d = np.array([1.0, 1.0, 1.0, L, L, L])      # the twist scaling, _numerics.twist_scale(L)
    D = np.outer(d, d)
    out = []
    for i, Ki in enumerate(K):
        if bad is None or i in bad:
            out.append(None)
        else:
            out.append(np.linalg.solve((Ki / D)[None], np.eye(6)[None])[0] / D)
    return out


def _flat(a, tail: tuple) -> np.ndarray:
    """``a`` (batch shape + ``tail``) with the batch flattened: (N,) + ``tail``."""
    return np.reshape(a, (-1,) + tail)


# -- a result: one posture or a batch --------------------------------------------------------------
def stiffness_to_dict(result, loaded=None) -> dict:
    """``StiffnessResult.to_dict``: the document of a single posture, or of a batch
    ``{"batch_shape": [...], "postures": [...]}`` (module docstring).

    Raises
    ------
    InputError
        The result has no posture (a hand-built result), or ``loaded`` is not of the same batch.
    """
    posture = getattr(result, "posture", None)
    if posture is None:
        raise InputError("this StiffnessResult carries no posture (it was not computed by "
                         "Robot.stiffness): its JSON document cannot name the pose and the joints",
                         argument="result")
    shape = tuple(result.batch_shape)
    if loaded is not None and tuple(loaded.batch_shape) != shape:
        raise InputError(f"the loaded result's batch shape {tuple(loaded.batch_shape)} is not the "
                         f"stiffness result's {shape}", argument="loaded")
    robot = posture.robot
    compliances = None if loaded is None else loaded_compliances(loaded)
    docs = [analysis_document(robot, posture, result, i, loaded, compliances)
            for i in range(int(np.prod(shape, dtype=int)))]
    return docs[0] if shape == () else _batch(shape, docs)


def loaded_to_dict(loaded) -> dict:
    """``LoadedResult.to_dict``: the ``"loaded"`` object of a single posture, or of a batch
    ``{"batch_shape": [...], "postures": [...]}``."""
    shape = tuple(loaded.batch_shape)
    compliances = loaded_compliances(loaded)
    docs = [loaded_document(loaded, i, compliances) for i in range(int(np.prod(shape, dtype=int)))]
    return docs[0] if shape == () else _batch(shape, docs)


def _batch(shape: tuple, documents: list) -> dict:
    return {"batch_shape": [int(n) for n in shape], "postures": documents}


# -- text and files --------------------------------------------------------------------------------
def dumps(doc) -> str:
    """``doc`` (JSON-ready) as the text ``analyze --json`` prints: indented by 2, strict JSON
    (non-ASCII characters escaped, no NaN or Infinity), ending with a newline."""
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def save_document(doc, path) -> Path:
    """Write ``doc`` (JSON-ready) to ``path`` as :func:`dumps` gives it (UTF-8); returns the path.

    Raises
    ------
    PkmstiffError
        The file cannot be written (no such directory, permission denied, a directory).
    """
    path = Path(path)
    text = dumps(doc)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PkmstiffError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
