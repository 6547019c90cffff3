"""The world: INTERACTION dataset reading, Lanelet2 roundabout maps, map matching,
the synthetic roundabout and the ``SMIRLRoundabout-v0`` Gymnasium environment.

Importing this package registers ``SMIRLRoundabout-v0``; without importing it,
``gymnasium.make("roundabout_env:SMIRLRoundabout-v0")`` does the same.
"""
from .dataset import InteractionDataset, read_tracks
from .errors import DataError
from .kinematics import DT, Kinematics, kinematics
from .reference import ReferencePath
from .registration import ENV_ID, register_envs
from .roadmap import RoadMap
from .tracks import Track

register_envs()

__all__ = ["DT", "DataError", "ENV_ID", "InteractionDataset", "Kinematics", "ReferencePath", "RoadMap",
           "Track", "kinematics", "read_tracks", "register_envs"]
