"""Plain torch modules of the paper's three models and the frozen instruction encoder.

No LeRobot import here: the policy (modeling_slotwm.py) wraps these modules.
"""

from lerobot_slotwm.nn.action_decoder import ActionDecoder, ActionDecoderConfig
from lerobot_slotwm.nn.lslotformer import LSlotFormer, WorldModelConfig
from lerobot_slotwm.nn.savi import SAVi, SAViConfig, SAViState
from lerobot_slotwm.nn.text_encoder import FrozenTextEncoder

__all__ = [
    "ActionDecoder",
    "ActionDecoderConfig",
    "FrozenTextEncoder",
    "LSlotFormer",
    "SAVi",
    "SAViConfig",
    "SAViState",
    "WorldModelConfig",
]
