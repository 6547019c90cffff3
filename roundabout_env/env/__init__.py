"""SMIRLRoundabout-v0: the Gymnasium environment replaying recorded roundabout traffic around an ego."""
from .actions import PROPOSAL_FEATURES, ProposalAction, ProposalRequest, Proposer
from .features import batch_features, last_step_terms
from .config import (ActionConfig, AgentsConfig, ConfigError, EnvConfig, ObservationConfig, RenderConfig,
                     RewardConfig, merge_config)
from .proposals import PlanningProblem, SamplerProposer
from .road import MapLane, MapRoadNetwork
from .roundabout import SMIRLRoundaboutEnv
from ..geometry import rectangles_overlap
from .vehicles import EgoVehicle, RecordedAgent, tracking_action

__all__ = ["SMIRLRoundaboutEnv", "EnvConfig", "AgentsConfig", "ObservationConfig", "ActionConfig", "RewardConfig",
           "RenderConfig", "ConfigError", "merge_config", "MapRoadNetwork", "MapLane", "EgoVehicle",
           "RecordedAgent", "rectangles_overlap", "tracking_action", "ProposalAction", "ProposalRequest",
           "Proposer", "PROPOSAL_FEATURES", "SamplerProposer", "PlanningProblem", "batch_features",
           "last_step_terms"]
