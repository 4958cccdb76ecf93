"""Skinned body model: rig import (glTF, built-in), DoF spec, rig reduction, LBS and its Jacobian."""
