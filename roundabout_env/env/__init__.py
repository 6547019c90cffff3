"""SMIRLRoundabout-v0: the Gymnasium environment replaying recorded roundabout traffic around an ego."""
from roundabout_env.env.actions import PROPOSAL_FEATURES, ProposalAction, ProposalRequest, Proposer
from roundabout_env.env.features import batch_features, last_step_terms
from roundabout_env.env.config import (ActionConfig, AgentsConfig, ConfigError, EnvConfig, ObservationConfig, RenderConfig,
                     RewardConfig, merge_config)
from roundabout_env.env.proposals import PlanningProblem, SamplerProposer
from roundabout_env.env.road import MapLane, MapRoadNetwork
from roundabout_env.env.roundabout import SMIRLRoundaboutEnv
from roundabout_env.geometry import rectangles_overlap
from roundabout_env.env.vehicles import EgoVehicle, RecordedAgent, tracking_action

__all__ = ["SMIRLRoundaboutEnv", "EnvConfig", "AgentsConfig", "ObservationConfig", "ActionConfig", "RewardConfig",
           "RenderConfig", "ConfigError", "merge_config", "MapRoadNetwork", "MapLane", "EgoVehicle",
           "RecordedAgent", "rectangles_overlap", "tracking_action", "ProposalAction", "ProposalRequest",
           "Proposer", "PROPOSAL_FEATURES", "SamplerProposer", "PlanningProblem", "batch_features",
           "last_step_terms"]
