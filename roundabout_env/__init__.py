"""The world: INTERACTION dataset reading, Lanelet2 roundabout maps, map matching, the synthetic
roundabout, the trajectory features of the paper, and the ``SMIRLRoundabout-v0`` Gymnasium environment.

This package is the foundation: it never imports ``irl``. Importing it registers ``SMIRLRoundabout-v0``;
without importing it, ``gymnasium.make("roundabout_env:SMIRLRoundabout-v0")`` does the same.

    from roundabout_env import InteractionDataset, load_scenario, feature_array, FeatureContext
"""
from roundabout_env.configs import ConfigError, merge_config
from roundabout_env.dataset import InteractionDataset, read_tracks
from roundabout_env.episode import Agents, Episode
from roundabout_env.errors import DataError
from roundabout_env.features import (FEATURE_WINDOW, ID_FEATURES, INTERACTION_FEATURES, NID_FEATURES, FeatureConfig,
                                     FeatureContext, compute_features, feature_array, fit_scales, per_step_terms,
                                     window_step_terms)
from roundabout_env.kinematics import DT, Kinematics, kinematics
from roundabout_env.reference import ReferencePath
from roundabout_env.registration import ENV_ID, register_envs
from roundabout_env.roadmap import RoadMap
from roundabout_env.scenario import load_scenario
from roundabout_env.tracks import Track

register_envs()

__all__ = ["Agents", "ConfigError", "DT", "DataError", "ENV_ID", "Episode", "FEATURE_WINDOW", "FeatureConfig",
           "FeatureContext", "ID_FEATURES", "INTERACTION_FEATURES", "InteractionDataset", "Kinematics",
           "NID_FEATURES", "ReferencePath", "RoadMap", "Track", "compute_features", "feature_array", "fit_scales",
           "kinematics", "load_scenario", "merge_config", "per_step_terms", "read_tracks", "register_envs",
           "window_step_terms"]
