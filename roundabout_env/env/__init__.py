"""SMIRLRoundabout-v0: the Gymnasium environment replaying recorded roundabout traffic around an ego."""
from roundabout_env.env.actions import PROPOSAL_FEATURES, ProposalAction, ProposalRequest, Proposer
from roundabout_env.env.config import (ActionConfig, AgentsConfig, ConfigError, EnvConfig, ObservationConfig,
                                       RenderConfig, RewardConfig, merge_config)
from roundabout_env.env.episodes import EpisodeLoader
from roundabout_env.env.planning import PlanningProblem
from roundabout_env.env.road import MapLane, MapRoadNetwork
from roundabout_env.env.roundabout import SMIRLRoundaboutEnv
from roundabout_env.env.vehicles import EgoVehicle, RecordedAgent, tracking_action

__all__ = ["SMIRLRoundaboutEnv", "EnvConfig", "AgentsConfig", "ObservationConfig", "ActionConfig", "RewardConfig",
           "RenderConfig", "ConfigError", "merge_config", "MapRoadNetwork", "MapLane", "EgoVehicle",
           "RecordedAgent", "tracking_action", "ProposalAction", "ProposalRequest", "Proposer",
           "PROPOSAL_FEATURES", "PlanningProblem", "EpisodeLoader"]
