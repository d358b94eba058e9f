"""Grasp proposers producing :class:`graspenvs.grasp_set.GraspSet` values."""

from grasp_models.antipodal import AntipodalProposer
from grasp_models.panda_hand import PandaHandModel
from grasp_models.pointcloud import cluster_points, estimate_normals, orient_normals, voxel_downsample

__all__ = ["AntipodalProposer", "PandaHandModel", "cluster_points", "estimate_normals", "orient_normals",
           "voxel_downsample"]
