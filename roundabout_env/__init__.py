"""The world: INTERACTION dataset reading, Lanelet2 roundabout maps, map matching,
the synthetic roundabout and the ``SMIRLRoundabout-v0`` Gymnasium environment.

Importing this package registers ``SMIRLRoundabout-v0``; without importing it,
``gymnasium.make("roundabout_env:SMIRLRoundabout-v0")`` does the same.
"""
from roundabout_env.dataset import InteractionDataset, read_tracks
from roundabout_env.errors import DataError
from roundabout_env.kinematics import DT, Kinematics, kinematics
from roundabout_env.reference import ReferencePath
from roundabout_env.registration import ENV_ID, register_envs
from roundabout_env.roadmap import RoadMap
from roundabout_env.tracks import Track

register_envs()

__all__ = ["DT", "DataError", "ENV_ID", "InteractionDataset", "Kinematics", "ReferencePath", "RoadMap",
           "Track", "kinematics", "read_tracks", "register_envs"]
