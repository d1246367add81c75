"""Model presets: ``fpic-model/1`` files shipped inside the package, named instead of a path
(``--model paper-rig``, ``fj.load_model("paper-rig")``).

``paper-rig`` is the joint calibration of the paper's rig (Tables III and IV together,
``python -m sims.calibrate``; docs/calibration.md): the plant's constants and the bench's
effects in ``params``, the encoder chain and deformation limit it was fitted with in
``loop``.
"""

from __future__ import annotations

import os
from importlib import resources

#: Preset name -> file in the package's ``presets`` folder.
MODEL_PRESETS: dict[str, str] = {"paper-rig": "paper-rig.json"}


def preset_path(name: str) -> str:
    """The file of the preset ``name``; ``ValueError`` naming the valid presets otherwise."""
    if name not in MODEL_PRESETS:
        raise ValueError(f"model preset {name!r} is not one of {', '.join(MODEL_PRESETS)}")
    return str(resources.files("fpic_jax").joinpath("presets", MODEL_PRESETS[name]))


def resolve_model(path_or_name: str) -> str:
    """A model file's path: a preset's name is its package file; a path that exists, or that
    looks like one (a folder separator or a ``.json`` suffix), is itself. Anything else is a
    ``ValueError`` naming the valid presets (a misspelt preset is not a missing file)."""
    s = str(path_or_name)
    if s in MODEL_PRESETS:
        return preset_path(s)
    if os.path.exists(s) or os.sep in s or "/" in s or s.lower().endswith(".json"):
        return s
    raise ValueError(f"model {s!r} is neither a file nor a preset (presets: "
                     f"{', '.join(MODEL_PRESETS)}; a file needs its .json suffix or a path)")
