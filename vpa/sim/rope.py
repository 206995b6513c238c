"""rope-static / rope-moving: a rope fixed at one end, manipulated among two obstacles.

Paper, section "Real Robot Rope Manipulation Domain": a rope fixed on one end moves between
two obstacles it cannot pass through; an action is a grasp point and a drop point; images
are preprocessed to one channel (Fig. "Preprocessing"). ``rope-static`` keeps the obstacles
fixed; ``rope-moving`` places (smaller) obstacles anew at every reset, from the seed.

Physics (pybullet): the rope is a planar chain of ``n_links`` capsules, a multibody with a
fixed base at the anchor and a revolute joint about z between consecutive links, so it is
inextensible and stays on the table plane. Per-link linear damping stands in for friction
with the table; the joints have no motors (a limp rope: joint friction changed the shapes
little and made each step 3× slower). The obstacles and the table's rim are static boxes
the capsules collide with.

Action ``(grasp_x_m, grasp_y_m, drop_x_m, drop_y_m)``, clipped to the table: the link whose
centre is nearest the grasp point, if within ``grasp_reach_m``, is held by a point-to-point
constraint whose pivot moves in a straight line to the drop point at ``drag_speed_m_s``
(one increment per 1/240 s physics step); the constraint's force is bounded, so obstacles
stop the rope instead of being crossed. The rope is then released and settles for
``settle_s``, after which its velocities are zeroed: the state (link positions) is then all
there is. A grasp that reaches no link leaves the rope as it was.

Images: the scene is rendered in colour, then mapped to one channel: rope 255, obstacles 128,
everything else 0. The context image is the obstacles alone.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from vpa.errors import SimError
from vpa.sim._bullet import p
from vpa.sim.base import (
    Env,
    FloatArray,
    ImageArray,
    connect_direct,
    require_choice,
    require_number,
    require_positive,
)
from vpa.sim.blocks import Rect
from vpa.sim.render import (
    IMAGE_SIZE_PX,
    RENDERERS,
    Rgb,
    TopDownCamera,
    blank,
    fill_box,
    fill_stroke,
    pybullet_rgba,
    render_pybullet,
    to_one_channel,
)

OBSTACLE_MODES = ("static", "moving")
MIN_LINKS = 15
MAX_LINKS = 200  # a pybullet body per link: more is a typo and a minutes-long reset

TABLE_RGB: Rgb = (60, 60, 60)
ROPE_RGB: Rgb = (235, 200, 40)
OBSTACLE_RGB: Rgb = (40, 80, 200)
BACKGROUND_LEVEL = 0
OBSTACLE_LEVEL = 128
ROPE_LEVEL = 255
PALETTE: tuple[tuple[Rgb, int], ...] = (
    (TABLE_RGB, BACKGROUND_LEVEL),
    (OBSTACLE_RGB, OBSTACLE_LEVEL),
    (ROPE_RGB, ROPE_LEVEL),
)
"""The one-channel preprocessing: background removed, obstacles grey, rope white."""

STATIC_OBSTACLES_XY: tuple[tuple[float, float], ...] = ((0.0, 0.2), (0.0, -0.2))
"""Obstacle centres of rope-static: the rope runs between them."""
_MOVING_REGION_X_M = (-0.2, 0.3)
_MOVING_REGION_Y_M = (-0.3, 0.3)
_MIN_OBSTACLE_GAP_M = 0.1  # a moving layout leaves the rope room to pass between obstacles

_DT_S = 1.0 / 240.0
_ROPE_Z_M = 0.03
_LINK_MASS_KG = 0.05
_LINEAR_DAMPING = 10.0  # per-link viscous drag: friction with the table
_ANGULAR_DAMPING = 10.0
_GRIP_FORCE_N = 20.0
_HOLD_STEPS = 12  # steps the grip stays at the drop point before release
_CLEARANCE_M = 0.005  # sampled ropes keep this much air to obstacles and the rim
_CHAIN_TOL = 0.1  # set_state accepts link spacings within 10 % of link_length_m


@dataclass(frozen=True)
class RopeConfig:
    """Parameters of the rope domains (``make_env("rope-static" | "rope-moving", **params)``).

    Attributes:
        obstacles: ``"static"`` or ``"moving"``; set by the registered name.
        n_links: Number of links (at least 15).
        link_length_m: Distance between consecutive joints, metres.
        rope_radius_m: Capsule radius (half the rope's thickness), metres.
        table_size_m: Side of the square table (and of the camera's view), metres.
        anchor_x_m: x of the rope's fixed end, metres.
        anchor_y_m: y of the rope's fixed end, metres.
        obstacle_size_m: Side of the square obstacles; None: 0.16 static, 0.11 moving.
        grasp_reach_m: A grasp takes the nearest link centre within this distance.
        max_drag_m: Largest drag of the random-poke and human policies, metres.
        drag_speed_m_s: Speed of the grip while dragging.
        settle_s: Simulated time the rope settles after release, seconds.
        success_threshold_m: Success when the mean per-link distance is below this.
        renderer: ``"numpy"`` (fast, default) or ``"pybullet"`` (tiny renderer).
    """

    obstacles: str = "static"
    n_links: int = 20
    link_length_m: float = 0.035
    rope_radius_m: float = 0.02
    table_size_m: float = 1.0
    anchor_x_m: float = -0.4
    anchor_y_m: float = 0.0
    obstacle_size_m: float | None = None
    grasp_reach_m: float = 0.05
    max_drag_m: float = 0.25
    drag_speed_m_s: float = 0.5
    settle_s: float = 0.25
    success_threshold_m: float = 0.05
    renderer: str = "numpy"

    def __post_init__(self) -> None:
        domain = f"rope-{self.obstacles}"
        require_choice("rope", "obstacles", self.obstacles, OBSTACLE_MODES)
        require_choice(domain, "renderer", self.renderer, RENDERERS)
        if isinstance(self.n_links, bool) or not isinstance(self.n_links, int):
            raise SimError(f"{domain}: n_links must be an int; got {self.n_links!r}")
        if not MIN_LINKS <= self.n_links <= MAX_LINKS:
            raise SimError(f"{domain}: n_links={self.n_links} is out of range; use "
                           f"{MIN_LINKS} to {MAX_LINKS}")
        require_number(domain, anchor_x_m=self.anchor_x_m, anchor_y_m=self.anchor_y_m)
        require_positive(
            domain,
            link_length_m=self.link_length_m,
            rope_radius_m=self.rope_radius_m,
            table_size_m=self.table_size_m,
            obstacle_size_m=self.resolved_obstacle_size_m,
            grasp_reach_m=self.grasp_reach_m,
            max_drag_m=self.max_drag_m,
            drag_speed_m_s=self.drag_speed_m_s,
            settle_s=self.settle_s,
            success_threshold_m=self.success_threshold_m,
        )
        inner = self.table_size_m / 2 - self.rope_radius_m
        if abs(self.anchor_x_m) > inner or abs(self.anchor_y_m) > inner:
            raise SimError(
                f"{domain}: anchor ({self.anchor_x_m}, {self.anchor_y_m}) is off the table; "
                f"keep |x|, |y| <= {inner:g}"
            )

    @property
    def resolved_obstacle_size_m(self) -> float:
        """``obstacle_size_m``, or the variant's default when it is None."""
        if self.obstacle_size_m is not None:
            return self.obstacle_size_m
        return 0.16 if self.obstacles == "static" else 0.11

    @property
    def rope_length_m(self) -> float:
        """Length of the rope's centreline."""
        return self.n_links * self.link_length_m


def segment_box_distance(nodes_xy: FloatArray, box: Rect) -> FloatArray:
    """Distance from each segment of a polyline to an axis-aligned box (0 where they meet).

    Args:
        nodes_xy: Polyline vertices, ``(K, 2)``.
        box: The box.

    Returns:
        ``(K - 1,)`` distances, metres.
    """
    a = nodes_xy[:-1]  # (S, 2)
    d = nodes_xy[1:] - a  # (S, 2)
    lo = np.asarray(box.center_xy) - np.asarray(box.half_xy)
    hi = np.asarray(box.center_xy) + np.asarray(box.half_xy)
    # Liang-Barsky: does the segment enter the box?
    t0 = np.zeros(len(a))
    t1 = np.ones(len(a))
    for axis in (0, 1):
        da = d[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[axis] - a[:, axis]) / da
            tb = (hi[axis] - a[:, axis]) / da
        parallel = da == 0
        inside = (a[:, axis] >= lo[axis]) & (a[:, axis] <= hi[axis])
        t_enter = np.where(parallel, np.where(inside, 0.0, 2.0), np.minimum(ta, tb))
        t_exit = np.where(parallel, np.where(inside, 1.0, -1.0), np.maximum(ta, tb))
        t0 = np.maximum(t0, t_enter)
        t1 = np.minimum(t1, t_exit)
    hits = t0 <= t1

    def point_box(pts: FloatArray) -> FloatArray:
        gap = np.maximum(np.maximum(lo - pts, pts - hi), 0.0)
        return np.hypot(gap[..., 0], gap[..., 1])

    ends = np.minimum(point_box(a), point_box(nodes_xy[1:]))  # (S,)
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    len2 = np.maximum(np.einsum("sd,sd->s", d, d), 1e-18)  # (S,)
    rel = corners[None, :, :] - a[:, None, :]  # (S, 4, 2)
    t = np.clip(np.einsum("scd,sd->sc", rel, d) / len2[:, None], 0.0, 1.0)  # (S, 4)
    gap = rel - t[:, :, None] * d[:, None, :]  # (S, 4, 2)
    corner = np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)  # (S,)
    return np.where(hits, 0.0, np.minimum(ends, corner))


class RopeEnv(Env):
    """A rope fixed at one end, dragged by grasp/drop actions among two obstacles."""

    has_context = True
    action_names = ("grasp_x_m", "grasp_y_m", "drop_x_m", "drop_y_m")

    def __init__(self, config: RopeConfig | None = None) -> None:
        """Create the pybullet client (the scene is built at each reset).

        Args:
            config: Domain parameters; defaults to :class:`RopeConfig`'s (rope-static).
        """
        self.config = config or RopeConfig()
        cfg = self.config
        super().__init__(cfg.success_threshold_m)
        self.name = f"rope-{cfg.obstacles}"
        self.image_shape = (IMAGE_SIZE_PX, IMAGE_SIZE_PX, 1)
        self.state_names = tuple(
            f"link{i}_{axis}_m" for i in range(cfg.n_links) for axis in ("x", "y")
        )
        self._table_half_m = cfg.table_size_m / 2
        reach = self._table_half_m - cfg.rope_radius_m
        self.action_low = np.full(4, -reach, dtype=np.float64)
        self.action_high = np.full(4, reach, dtype=np.float64)
        self._camera = TopDownCamera(self._table_half_m, IMAGE_SIZE_PX)
        self._anchor = np.array([cfg.anchor_x_m, cfg.anchor_y_m], dtype=np.float64)
        self._obstacles: list[Rect] = []
        self._context_image: ImageArray | None = None
        self._rope = -1
        self._joints = list(range(cfg.n_links))
        self._client = connect_direct(self.name)

    # ----------------------------------------------------------------- scene

    def _build_world(self, headings: FloatArray) -> None:
        """Rebuild the whole pybullet world: same calls in the same order every reset."""
        cid = self._client
        cfg = self.config
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=_DT_S, deterministicOverlappingPairs=1, physicsClientId=cid
        )
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        h = self._table_half_m
        table = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[h * 1.1, h * 1.1, 0.01],
            rgbaColor=pybullet_rgba(TABLE_RGB),
            physicsClientId=cid,
        )
        p.createMultiBody(0, -1, table, [0.0, 0.0, -0.01], physicsClientId=cid)
        # The rim: four static boxes just outside the table keep the rope on it.
        for cx, cy, hx, hy in (
            (h + 0.1, 0.0, 0.1, h + 0.2),
            (-h - 0.1, 0.0, 0.1, h + 0.2),
            (0.0, h + 0.1, h + 0.2, 0.1),
            (0.0, -h - 0.1, h + 0.2, 0.1),
        ):
            rim = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, 0.1], physicsClientId=cid)
            p.createMultiBody(0, rim, -1, [cx, cy, 0.1], physicsClientId=cid)
        for box in self._obstacles:
            half = [box.half_xy[0], box.half_xy[1], 0.1]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(
                p.GEOM_BOX,
                halfExtents=half,
                rgbaColor=pybullet_rgba(OBSTACLE_RGB),
                physicsClientId=cid,
            )
            p.createMultiBody(
                0, col, vis, [box.center_xy[0], box.center_xy[1], 0.1], physicsClientId=cid
            )
        if cfg.renderer == "pybullet":
            # Rendered before the rope exists: the obstacles alone.
            self._context_image = to_one_channel(render_pybullet(cid, self._camera), PALETTE)
        self._rope = self._create_rope()
        self._set_headings(headings)

    def _create_rope(self) -> int:
        cid = self._client
        cfg = self.config
        n, length, radius = cfg.n_links, cfg.link_length_m, cfg.rope_radius_m
        along_x = p.getQuaternionFromEuler([0.0, math.pi / 2, 0.0])  # capsule axis z -> x
        centre = [length / 2, 0.0, 0.0]  # shape frames are relative to the link (joint) frame
        col = p.createCollisionShape(
            p.GEOM_CAPSULE,
            radius=radius,
            height=length,
            collisionFramePosition=centre,
            collisionFrameOrientation=along_x,
            physicsClientId=cid,
        )
        vis = p.createVisualShape(
            p.GEOM_CAPSULE,
            radius=radius,
            length=length,
            visualFramePosition=centre,
            visualFrameOrientation=along_x,
            rgbaColor=pybullet_rgba(ROPE_RGB),
            physicsClientId=cid,
        )
        rope = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[self._anchor[0], self._anchor[1], _ROPE_Z_M],
            linkMasses=[_LINK_MASS_KG] * n,
            linkCollisionShapeIndices=[col] * n,
            linkVisualShapeIndices=[vis] * n,
            linkPositions=[[0.0, 0.0, 0.0]] + [[length, 0.0, 0.0]] * (n - 1),
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
            linkInertialFramePositions=[[length / 2, 0.0, 0.0]] * n,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
            linkParentIndices=list(range(n)),  # link i hangs from link i-1 (0: the base)
            linkJointTypes=[p.JOINT_REVOLUTE] * n,
            linkJointAxis=[[0.0, 0.0, 1.0]] * n,
            physicsClientId=cid,
        )
        p.changeDynamics(
            rope,
            -1,
            linearDamping=_LINEAR_DAMPING,
            angularDamping=_ANGULAR_DAMPING,
            physicsClientId=cid,
        )
        p.setJointMotorControlArray(
            rope,
            self._joints,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * n,
            forces=[0.0] * n,
            physicsClientId=cid,  # no default motors: a limp rope
        )
        return rope

    def _set_headings(self, headings: FloatArray) -> None:
        """Pose the rope by the absolute heading of each link (radians), at rest."""
        rel = np.diff(np.concatenate([[0.0], headings]))
        rel = (rel + math.pi) % (2 * math.pi) - math.pi
        for joint, angle in zip(self._joints, rel, strict=True):
            p.resetJointState(self._rope, joint, float(angle), 0.0, physicsClientId=self._client)

    def _nodes_from_headings(self, headings: FloatArray) -> FloatArray:
        steps = self.config.link_length_m * np.stack([np.cos(headings), np.sin(headings)], axis=1)
        return np.concatenate([self._anchor[None, :], self._anchor + np.cumsum(steps, axis=0)])

    def _links(self) -> tuple[FloatArray, FloatArray]:
        """``(centres (N, 2), nodes (N + 1, 2))`` of the rope as pybullet has it."""
        states: Any = p.getLinkStates(
            self._rope, self._joints, computeForwardKinematics=1, physicsClientId=self._client
        )
        centres = np.array([s[0][:2] for s in states], dtype=np.float64)
        frames = np.array([s[4][:2] for s in states], dtype=np.float64)
        tail = 2.0 * centres[-1] - frames[-1]
        return centres, np.concatenate([frames, tail[None, :]])

    def _clearance(self, nodes: FloatArray) -> float:
        """Smallest gap between the rope's surface and an obstacle or the table rim."""
        radius = self.config.rope_radius_m
        rim = float(np.min(self._table_half_m - np.abs(nodes))) - radius
        gaps = [float(segment_box_distance(nodes, box).min()) - radius for box in self._obstacles]
        return min([rim, *gaps])

    def _sample_headings(self, rng: np.random.Generator) -> FloatArray:
        """Random smooth rope shapes (rejection) that clear the obstacles and the rim."""
        n = self.config.n_links
        for _ in range(2_000):
            heading = rng.uniform(-1.2, 1.2)
            bends = rng.uniform(-0.3, 0.3, size=n)
            bends[0] = 0.0
            headings = heading + np.cumsum(bends)
            if self._clearance(self._nodes_from_headings(headings)) >= _CLEARANCE_M:
                return headings
        raise SimError(f"{self.name}: could not place the rope clear of the obstacles")

    def _sample_obstacles(self, rng: np.random.Generator) -> list[Rect]:
        half = self.config.resolved_obstacle_size_m / 2
        if self.config.obstacles == "static":
            return [Rect((x, y), (half, half)) for x, y in STATIC_OBSTACLES_XY]
        for _ in range(2_000):
            xs = rng.uniform(*_MOVING_REGION_X_M, size=2)
            ys = rng.uniform(*_MOVING_REGION_Y_M, size=2)
            gap = max(abs(xs[0] - xs[1]), abs(ys[0] - ys[1])) - 2 * half
            anchor_gap = min(
                max(abs(x - self._anchor[0]), abs(y - self._anchor[1])) - half
                for x, y in zip(xs, ys, strict=True)
            )
            if gap >= _MIN_OBSTACLE_GAP_M and anchor_gap >= 0.1:
                return [
                    Rect((float(x), float(y)), (half, half)) for x, y in zip(xs, ys, strict=True)
                ]
        raise SimError(f"{self.name}: could not place the obstacles")

    def _reset_scene(self, rng: np.random.Generator) -> None:
        self._obstacles = self._sample_obstacles(rng)
        self._context_image = None
        headings = self._sample_headings(rng)
        self._build_world(headings)

    # ----------------------------------------------------------------- dragging

    def _drag(self, link: int, target_xy: FloatArray) -> float:
        """Drag ``link`` to ``target_xy``, release, settle, stop. Returns the miss distance."""
        cid = self._client
        cfg = self.config
        start = self._links()[0][link]
        grip = p.createConstraint(
            self._rope,
            link,
            -1,
            -1,
            p.JOINT_POINT2POINT,
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [float(start[0]), float(start[1]), _ROPE_Z_M],
            physicsClientId=cid,
        )
        n_steps = max(
            1, math.ceil(float(np.linalg.norm(target_xy - start)) / (cfg.drag_speed_m_s * _DT_S))
        )
        for i in range(1, n_steps + _HOLD_STEPS + 1):
            pivot = start + (target_xy - start) * min(i / n_steps, 1.0)
            p.changeConstraint(
                grip,
                [float(pivot[0]), float(pivot[1]), _ROPE_Z_M],
                maxForce=_GRIP_FORCE_N,
                physicsClientId=cid,
            )
            p.stepSimulation(physicsClientId=cid)
        p.removeConstraint(grip, physicsClientId=cid)
        for _ in range(round(cfg.settle_s / _DT_S)):
            p.stepSimulation(physicsClientId=cid)
        # At rest: zero the joint velocities so the link positions are the whole state.
        joint_states: Any = p.getJointStates(self._rope, self._joints, physicsClientId=cid)
        for joint, js in zip(self._joints, joint_states, strict=True):
            p.resetJointState(self._rope, joint, js[0], 0.0, physicsClientId=cid)
        return float(np.linalg.norm(self._links()[0][link] - target_xy))

    def _apply_action(self, action: FloatArray) -> dict[str, Any]:
        centres = self._links()[0]
        dist = np.linalg.norm(centres - action[:2], axis=1)
        link = int(np.argmin(dist))
        if dist[link] > self.config.grasp_reach_m:
            return {"grasped_link": -1, "drop_miss_m": float("nan")}
        miss = self._drag(link, action[2:])
        return {"grasped_link": link, "drop_miss_m": miss}

    # ----------------------------------------------------------------- Env

    def observe(self) -> ImageArray:
        """A ``(64, 64, 1)`` uint8 image: rope 255, obstacles 128, background 0."""
        self._check_ready()
        if self.config.renderer == "pybullet":
            return to_one_channel(render_pybullet(self._client, self._camera), PALETTE)
        image = self._draw_rgb()
        fill_stroke(image, self._camera, self._links()[1], self.config.rope_radius_m, ROPE_RGB)
        return to_one_channel(image, PALETTE)

    def _draw_rgb(self) -> ImageArray:
        image = blank(self._camera, TABLE_RGB)
        for box in self._obstacles:
            fill_box(image, self._camera, box.center_xy, box.half_xy, OBSTACLE_RGB)
        return image

    def context(self) -> ImageArray:
        """The obstacles alone, preprocessed like :meth:`observe` (no rope)."""
        self._check_ready()
        if self._context_image is None:
            self._context_image = to_one_channel(self._draw_rgb(), PALETTE)
        return self._context_image.copy()

    @property
    def obstacles(self) -> list[Rect]:
        """This episode's obstacle boxes."""
        self._check_ready()
        return list(self._obstacles)

    def get_state(self) -> FloatArray:
        """Link centres ``(x0, y0, x1, y1, ...)`` from the fixed end, metres."""
        self._check_ready()
        return self._links()[0].ravel()

    def rope_nodes(self, state: npt.ArrayLike | None = None) -> FloatArray:
        """The rope's joint positions ``(N + 1, 2)``, from the anchor to the free end.

        Args:
            state: A state vector; None for the current rope.
        """
        self._check_ready()
        if state is None:
            return self._links()[1]
        return self._nodes_from_headings(self._headings_from_state(self.check_state(state)))

    def _headings_from_state(self, state: FloatArray) -> FloatArray:
        centres = state.reshape(-1, 2)
        half = self.config.link_length_m / 2
        node = self._anchor.copy()
        headings = np.empty(len(centres), dtype=np.float64)
        for i, c in enumerate(centres):
            v = c - node
            if abs(math.hypot(v[0], v[1]) - half) > _CHAIN_TOL * 2 * half:
                raise SimError(
                    f"{self.name}: invalid state: link {i} centre {c.tolist()} is "
                    f"{math.hypot(v[0], v[1]):.4f} m from its joint {node.tolist()}; a rope "
                    f"state has link centres {half:g} m along from each joint"
                )
            headings[i] = math.atan2(v[1], v[0])
            node = node + 2 * half * np.array([math.cos(headings[i]), math.sin(headings[i])])
        return headings

    def set_state(self, state: npt.ArrayLike) -> None:
        """Pose the rope, at rest, with its link centres at ``state`` (projected onto the chain).

        Raises:
            SimError: If the state is malformed, is not a chain of links from the anchor, or
                puts the rope into an obstacle or off the table.
        """
        self._check_ready()
        headings = self._headings_from_state(self.check_state(state))
        clearance = self._clearance(self._nodes_from_headings(headings))
        if clearance < -0.5 * self.config.rope_radius_m:
            raise SimError(
                f"{self.name}: invalid state: the rope enters an obstacle or leaves the table "
                f"by {-clearance:.3f} m"
            )
        self._set_headings(headings)

    def params(self) -> dict[str, Any]:
        """The config plus ``obstacles_xy_m`` and ``obstacle_half_m`` of this episode."""
        self._check_ready()
        return {
            **asdict(self.config),
            "obstacle_size_m": self.config.resolved_obstacle_size_m,
            "obstacles_xy_m": [list(box.center_xy) for box in self._obstacles],
            "obstacle_half_m": self.config.resolved_obstacle_size_m / 2,
            "anchor_xy_m": self._anchor.tolist(),
        }

    def sample_action(self, rng: np.random.Generator) -> FloatArray:
        """Grasp near a random link (within half the reach) and drop within ``max_drag_m``."""
        self._check_ready()
        centres = self._links()[0]
        link = centres[int(rng.integers(len(centres)))]
        grasp = link + _disk(rng, 0.5 * self.config.grasp_reach_m)
        drop = link + _disk(rng, self.config.max_drag_m)
        return np.clip(np.concatenate([grasp, drop]), self.action_low, self.action_high)

    def human_move(self, rng: np.random.Generator) -> None:
        """Drag a random link (no reach limit) up to ``max_drag_m`` away and let it settle."""
        self._check_ready()
        centres = self._links()[0]
        link = int(rng.integers(len(centres)))
        target = np.clip(
            centres[link] + _disk(rng, self.config.max_drag_m),
            self.action_low[:2],
            self.action_high[:2],
        )
        self._drag(link, target)

    def distance(self, state: npt.ArrayLike, goal: npt.ArrayLike) -> float:
        """Mean over links of the L2 distance between corresponding link centres."""
        diff = (self.check_state(state) - self.check_state(goal)).reshape(-1, 2)
        return float(np.mean(np.hypot(diff[:, 0], diff[:, 1])))

    def sample_state(self, rng: np.random.Generator) -> FloatArray:
        """A random smooth rope shape clear of this episode's obstacles."""
        self._check_ready()
        headings = self._sample_headings(rng)
        nodes = self._nodes_from_headings(headings)
        return (0.5 * (nodes[:-1] + nodes[1:])).ravel()

    def _close(self) -> None:
        p.disconnect(physicsClientId=self._client)


def _disk(rng: np.random.Generator, radius: float) -> FloatArray:
    """A point uniform in a disk of ``radius`` around the origin."""
    r = radius * math.sqrt(rng.uniform())
    a = rng.uniform(-math.pi, math.pi)
    return np.array([r * math.cos(a), r * math.sin(a)], dtype=np.float64)
