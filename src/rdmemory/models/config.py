"""The model's configuration: sizes of E_p, E, the decoders and delta_l, and which memory it keeps.

Stored in every checkpoint's ``model.json`` and rebuilt from it on load. Kept apart from the modules so that
the memory code, the checkpoint reader and the training config can name a model without building one.
"""

from __future__ import annotations

import json
import math
import typing
from dataclasses import asdict, dataclass, field, fields

# doom / loom: the paper's explicit memories; baseline: its implicit-memory Baseline; nomemory: the prior work.
MEMORIES = ("doom", "loom", "baseline", "nomemory")
ACTION_DIM = 3  # theta as M_ac_l takes it (``relational.encode_action_params``)
BOX_DIM = 6  # a box as the state holds it with ``box_state``: [min xyz ; max xyz]


def check_types(cfg) -> None:
    """Every field of the dataclass ``cfg`` holds its annotated type, sizes positive and numbers finite
    (a config read from JSON may hold ``"16"`` or ``-1``); ValueError naming the field and value."""
    hints = typing.get_type_hints(type(cfg))
    for f in fields(cfg):
        v, tp = getattr(cfg, f.name), hints[f.name]
        args = typing.get_args(tp)
        kinds = args if typing.get_origin(tp) is tuple else ()
        values = v if kinds and isinstance(v, tuple) else (v,)
        want = kinds[0] if kinds else tp
        if kinds and not (isinstance(v, tuple) and (len(v) == len(kinds) or Ellipsis in kinds)):
            raise ValueError(f"{f.name} must be a tuple of {len(kinds)} {want.__name__}, got {v!r}")
        for x in values:
            if want is bool:
                ok = isinstance(x, bool)
            elif want is int:
                ok = isinstance(x, int) and not isinstance(x, bool) and (x > 0 or f.name == "dropout")
            elif want is float:
                ok = isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x >= 0
            elif want is str:
                ok = isinstance(x, str)
            else:
                ok = isinstance(x, want)
            if not ok:
                raise ValueError(f"{f.name} must be {'positive ' if want in (int, float) else ''}"
                                 f"{getattr(want, '__name__', want)}, got {v!r}")


@dataclass(frozen=True)
class PointConvConfig:
    n_points: int = 128
    centres: tuple[int, int] = (64, 32)
    neighbours: tuple[int, int] = (8, 8)
    channels: tuple[int, int, int] = (32, 64, 128)
    bandwidths: tuple[float, float, float] = (0.1, 0.2, 0.4)
    weight_channels: int = 8

    def __post_init__(self) -> None:
        check_types(self)
        if self.centres[0] > self.n_points or self.centres[1] > self.centres[0]:
            raise ValueError(f"centres {self.centres} must be non-increasing and <= n_points {self.n_points}")
        if self.weight_channels < 1:
            raise ValueError(f"weight_channels must be >= 1, got {self.weight_channels}")
        if self.neighbours[0] > self.n_points or self.neighbours[1] > self.centres[0]:
            raise ValueError(f"neighbours {self.neighbours} exceed the points available to each layer")


# Named E_p sizes (``TrainConfig.pointconv``). "reference" is the PointConv reference code's (128 / 64 centres, 8 / 16
# neighbours, a 16-channel weight net), about 2.4 times the training time of "default" on a CPU
# (``benchmarks/training_speed.py``).
POINTCONV_PRESETS = {
    "default": PointConvConfig(),
    "reference": PointConvConfig(centres=(128, 64), neighbours=(8, 16), weight_channels=16),
}


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the model; stored in every checkpoint's JSON."""

    memory: str = "doom"
    n_ids: int = 16
    point_dim: int = 128
    id_dim: int = 128
    width: int = 256
    heads: int = 2
    layers: int = 2
    ff: int = 512
    dropout: float = 0.0
    decoder_hidden: int = 128
    # Hidden layers of D_r's MLP, each decoder_hidden wide. The authors' code has two (512 -> 64 -> 64 -> 9); the
    # shipped models and the recipe have one, since two scored no better on the tuning splits (BENCHMARKS.md).
    # A checkpoint written before this field existed has one.
    relation_layers: int = 1
    # Not in the paper: before delta_l, add to every object token an embedding of where the skill sends the
    # acted-on object relative to that object's decoded position (RelationalDynamics.step). The paper's
    # action token gives the target in world coordinates only, and a planner then finds targets (far
    # edges of the workspace) where the model predicts inside(a, container) more strongly than over the
    # container itself.
    relative_action: bool = False
    # Not in the paper: a push's action token also reads where the stroke sends the object in the world frame, its
    # centre as D_p decodes it plus the push's (dx, dy). A placement's theta is its target; a push's is a
    # displacement, which delta_l must add to a position held in 256 latent numbers: its pushes end 2.0-2.6 cm off
    # (median), its placements 1.3-1.5 cm, the simulator repeats a push to 0.3 cm (BENCHMARKS.md, *Push outcomes*).
    push_target: bool = False
    # Not in the paper: delta_l's output for each token is a gated step from its input, x' = x + g (f - x) with
    # g = sigmoid(w . f + b) per token (``LatentDynamics``), so that a token the action does not touch can keep its
    # latent exactly. Without it D_p moves an object nothing touched by 0.6-0.8 cm (median) in one step, which costs
    # about 0.01 of after-action relation F1 (BENCHMARKS.md, *What the relation targets ask of the position*).
    gated_dynamics: bool = False
    # Not in the paper: delta_l's transformer reads the acted-on object's token with a learned vector added
    # (``RelationalDynamics.actor``), as the state's own token it carries forward does not. Without it, which token
    # the action acts on is found only by matching the action token's ID embedding with the object tokens' ones,
    # and the acted-on object's predicted place costs the most after-action relation F1 of any object's
    # (0.016-0.021, BENCHMARKS.md, *Where the position is lost*).
    actor_token: bool = False
    # Not in the paper: add to E_p's feature an embedding of the cloud's extent (its min and max along each world
    # axis; ``ExtentEncoder``). Every relation but contact is a rule on box faces, and E_p's last layer sums over
    # points, which keeps a cloud's centroid better than its extremes.
    extent_token: bool = False
    # Not in the paper: D_r also reads each segment's box as the model itself decodes it (``BoxDecoder``, trained
    # by a box loss). Every relation but contact is a threshold on box faces; given [x_i ; x_j] alone, D_r must
    # find those faces in 512 latent dimensions, and it learned front/behind, below, boundary and inside poorly.
    box_relations: bool = False
    # Not in the paper: E_p reads each cloud relative to its own box centre, and the centre and half-extent reach
    # P^i_t through a sinusoidal embedding (``CloudFrame``). With world-frame clouds, E_p's LayerNorms and its sum
    # over points leave D_p about 1-2 cm off in x and y on visible objects, whose cloud's own box centre is 0.2-0.5
    # cm off (``benchmarks/perception.py``): coarse beside rules on box faces a few cm apart.
    centred_clouds: bool = False
    # Not in the paper: the state of a segment is [x ; b], b = 10 x [min ; max] of its cloud's box (decimetres), so
    # D_r reads both boxes exactly where a cloud is seen. delta_l moves b by D_p's predicted position change (as
    # DOOM moves a remembered cloud); LOOM carries it with x'. An MLP like D_r's on the two visible boxes alone
    # learns the labels to F1 0.97 where D_r on the latents reaches 0.89-0.93; measured, D_r given the exact boxes
    # this way still reaches 0.89 on visible pairs and -0.01 F1 overall (BENCHMARKS.md), so it is off.
    box_state: bool = False
    # Not in the paper (needs ``box_state``): D_r adds to its logits those of a small MLP on the pair's box geometry
    # (``PairGeometry``: the gaps between the two boxes' faces along each axis and the boxes' sizes) and a few
    # numbers of each latent, which say what kind of object it is. Read off the state's [x ; b], b in a concatenation
    # of 512 latent numbers, the faces stayed unused; as differences of faces, every rule but contact is one
    # threshold. ``rdmemory refit --box-pairs`` gives a trained model this D_r. Measured: 0.974 on pairs of visible
    # segments (0.958 without), +0.005 / +0.007 F1 after an action, where the boxes are moved by D_p's predicted
    # displacement, and dump plans fail with it (BENCHMARKS.md), so it is off.
    box_pairs: bool = False
    # D_r's MLP on [x_i ; x_j]. Off (with box_pairs only), D_r is PairGeometry alone: the latents reach it through
    # PairGeometry's few kind numbers, so what delta_l's predicted latents get wrong about geometry cannot override
    # the boxes. Measured: no better than with the MLP (BENCHMARKS.md).
    relation_latents: bool = True
    pointconv: PointConvConfig = field(default_factory=PointConvConfig)

    def __post_init__(self) -> None:
        check_types(self)
        if self.memory not in MEMORIES:
            raise ValueError(f"memory must be one of {MEMORIES}, got {self.memory!r}")
        if self.point_dim + self.id_dim != self.width:
            raise ValueError(f"point_dim + id_dim must equal width: "
                             f"{self.point_dim} + {self.id_dim} != {self.width}")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if self.pointconv.channels[-1] != self.point_dim:
            raise ValueError(f"pointconv output {self.pointconv.channels[-1]} != point_dim {self.point_dim}")
        if self.box_state and self.box_relations:
            raise ValueError("box_state and box_relations both give D_r a box; choose one")
        if self.box_pairs and not self.box_state:
            raise ValueError("box_pairs reads the boxes of box_state; set box_state too")
        if not self.relation_latents and not self.box_pairs:
            raise ValueError("relation_latents off leaves D_r PairGeometry alone; it needs box_pairs")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    @property
    def state_dim(self) -> int:
        """Width of a segment's state: E's width, and the box's 6 numbers with ``box_state``."""
        return self.width + (BOX_DIM if self.box_state else 0)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        pc = d.pop("pointconv", {})
        pc = {k: tuple(v) if isinstance(v, list) else v for k, v in pc.items()}
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown model config fields {sorted(unknown)}")
        return cls(**d, pointconv=PointConvConfig(**pc))
