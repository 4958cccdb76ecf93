"""Skinned body model: rig import (glTF, built-in), DoF spec, rig reduction, LBS and its Jacobian.

Entry point: `load_model(path_or_"builtin", spec_path=None) -> BodyModel` (`skintrack.model.load`).
"""
