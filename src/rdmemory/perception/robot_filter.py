"""Robot self-filter: remove the points that lie on the arm, from its geometry and joint state.

Forward kinematics of the robot-only Panda model (``sim.robot.panda_spec``) at the given joint positions
places every link; a point is on the robot when it lies inside a link's convex hull grown by ``margin``
(MuJoCo collides with the same hulls). Correct at any arm pose, not only at home.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from rdmemory.sim.robot import panda_spec

N_JOINTS = 9  # 7 arm joints + 2 fingers, the robot's qpos in every world


class RobotSelfFilter:
    def __init__(self, margin: float = 0.015) -> None:
        if margin < 0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        self.margin = margin
        self.model = panda_spec().compile()
        self.data = mujoco.MjData(self.model)
        self._halfspaces: list[tuple[int, np.ndarray]] = []  # (geom id, (F, 4) local-frame equations)
        m = self.model
        for g in range(m.ngeom):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mesh = m.geom_dataid[g]
                a, n = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
                eq = ConvexHull(m.mesh_vert[a:a + n]).equations  # n . x + d <= 0 inside
            elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                s = m.geom_size[g]
                normals = np.vstack([np.eye(3), -np.eye(3)])
                eq = np.hstack([normals, -np.concatenate([s, s])[:, None]])
            else:
                continue
            self._halfspaces.append((g, eq))

    def robot_mask(self, points: np.ndarray, joint_positions: np.ndarray) -> np.ndarray:
        """(P,) bool: which of ``points`` (P, 3) lie on the robot at ``joint_positions`` (9,) or (7,)."""
        q = np.asarray(joint_positions, dtype=np.float64).reshape(-1)
        if q.size not in (7, N_JOINTS) or not np.isfinite(q).all():
            raise ValueError(f"joint_positions must be 7 or 9 finite numbers, got {q.tolist()}")
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (P, 3), got {pts.shape}")
        self.data.qpos[:] = 0.0
        self.data.qpos[: q.size] = q
        mujoco.mj_kinematics(self.model, self.data)
        mask = np.zeros(len(pts), dtype=bool)
        for g, eq in self._halfspaces:
            local = (pts - self.data.geom_xpos[g]) @ self.data.geom_xmat[g].reshape(3, 3)  # world -> geom frame
            mask |= (local @ eq[:, :3].T + eq[:, 3] <= self.margin).all(axis=1)
        return mask
