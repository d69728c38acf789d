"""Model builder: robot config + terrain -> MuJoCo model (MJCF)."""
from .builder import ModelInfo, build_model, build_xml

__all__ = ["ModelInfo", "build_model", "build_xml"]
