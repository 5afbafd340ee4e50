"""Modality experts: an observation encoder plus a conditional 1D U-Net over the whole bimanual action chunk."""

from .conditioning import ConditionEncoder
from .expert import ModalityExpert

__all__ = ["ConditionEncoder", "ModalityExpert"]
