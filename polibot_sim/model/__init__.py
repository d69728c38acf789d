"""Model builder: robot config + terrain -> MuJoCo model (MjSpec, MJCF)."""
from .builder import ModelInfo, build_model, build_spec, build_xml, model_xml

__all__ = ["ModelInfo", "build_model", "build_spec", "build_xml", "model_xml"]
