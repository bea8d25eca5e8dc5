"""bwuq: Bouc-Wen identification of hysteretic isolators from periodic tests, with uncertainty."""

from .errors import BwuqError, ModelError, RecordError
from .model import BoucWen

__all__ = ["BoucWen", "BwuqError", "ModelError", "RecordError"]
__version__ = "0.1.0"
