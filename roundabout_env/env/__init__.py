"""SMIRLRoundabout-v0: the Gymnasium environment replaying recorded roundabout traffic around an ego."""
from .actions import ProposalAction, ProposalRequest, Proposer
from .config import (ActionConfig, AgentsConfig, ConfigError, EnvConfig, ObservationConfig, RenderConfig,
                     RewardConfig, merge_config)
from .road import MapLane, MapRoadNetwork
from .roundabout import SMIRLRoundaboutEnv
from .vehicles import EgoVehicle, RecordedAgent, rectangles_overlap, tracking_action

__all__ = ["SMIRLRoundaboutEnv", "EnvConfig", "AgentsConfig", "ObservationConfig", "ActionConfig", "RewardConfig",
           "RenderConfig", "ConfigError", "merge_config", "MapRoadNetwork", "MapLane", "EgoVehicle",
           "RecordedAgent", "rectangles_overlap", "tracking_action", "ProposalAction", "ProposalRequest",
           "Proposer"]
