"""The model's configs: one validated dataclass per component, saved beside every checkpoint.

    python -c "from seamgpt.train.model import ModelConfig; print(ModelConfig().to_dict())"   # the paper's size
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from seamgpt.seam_extract.options import check_keys, from_mapping
from seamgpt.tokenizer.tokens import N_BINS, VOCAB_SIZE  # tokens 0..N_BINS-1 are coordinate bins, then BOS, EOS, PAD


# The defaults are the trained model (the shipped weights' options) at the paper's size; the
# presets (train/config.py) change only the size fields: the point counts, latents, widths, heads,
# depths, Fourier frequencies of the points, mlp_ratio, max_positions and anchor_max. What each
# option brought, and the options measured worse and deleted, is in bench/RESULTS.md.


@dataclass
class EncoderConfig:
    """Point encoder (Hunyuan3D-2 ShapeVAE style)."""

    n_vertex_points: int = 30720
    n_edge_points: int = 30720
    n_latents: int = 3072
    width: int = 1024
    n_heads: int = 16
    n_self_layers: int = 8
    latent_dim: int = 64
    n_freqs: int = 8
    # the log-variance head's bias at init: 0 (std 1) drowns the latent in sampling noise at the
    # start; a low value starts near a deterministic auto-encoder and lets the KL term open it
    logvar_init: float = -6.0

    def __post_init__(self) -> None:
        for name in ("n_vertex_points", "n_edge_points", "n_latents", "width", "n_heads", "latent_dim"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"EncoderConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.n_self_layers < 0 or self.n_freqs < 0:
            raise ValueError("EncoderConfig.n_self_layers and n_freqs must be >= 0")
        if self.width % self.n_heads:
            raise ValueError(f"EncoderConfig.width {self.width} not divisible by n_heads {self.n_heads}")
        if self.n_latents > self.n_vertex_points + self.n_edge_points:
            raise ValueError("EncoderConfig.n_latents must not exceed the number of points")

    @property
    def n_points(self) -> int:
        return self.n_vertex_points + self.n_edge_points


@dataclass
class DecoderConfig:
    """Hourglass decoder. `pre[i]` / `post[i]` layers run at level i before / after the
    shortened levels, `mid` layers at the shortest level. Flat: shortening=(), pre=post=()."""

    width: int = 1536
    n_heads: int = 16
    head_dim: int = 64
    shortening: tuple = (3, 2)
    pre: tuple = (2, 4)
    mid: int = 12
    post: tuple = (4, 2)
    max_positions: int = 36864
    mlp_ratio: float = 4.0
    vocab_size: int = VOCAB_SIZE
    n_r_tokens: int = 1
    n_slots: int = 6  # learned embedding of the coordinate slot (head/tail x y/z/x); 0 disables
    # coordinates as values: sin/cos of the bin value at this many frequencies, with learned
    # projections, added to the input embedding and to the output logits of the 1024 bins (so
    # that bin 500 starts out next to 501); 0 disables
    value_freqs: int = 32
    # copy head: a pointer over the vertices already written in the window, mixed with the token
    # distribution (train/model/copy_head.py); pointer_dim is its key/query width
    pointer: bool = True
    pointer_dim: int = 64
    # anchor head (needs pointer): the same softmax also points at the mesh's own distinct
    # vertices ("anchors", at their bin centres, passed beside the points: train.data
    # SampleConfig.n_anchors, tokenizer.vertex_anchors), at most anchor_max of them, each
    # spreading its mass over the bins within anchor_radius of its own by a learned Gaussian
    anchor_pointer: bool = True
    anchor_radius: int = 2
    anchor_freqs: int = 10
    anchor_max: int = 8192
    anchor_sigma: float = 0.5  # initial width of the anchor kernel, in bins (learned per coordinate)
    # an anchor stays a candidate for coordinate j of an endpoint only while each coordinate
    # already written for that endpoint is within this many bins of the anchor's (the copy head's
    # exact-prefix rule, with slack)
    anchor_match: int = 1
    # the copy and anchor candidates of an endpoint are only those that keep the tokenizer's
    # order (train/decoding.py): a tail above its head (and above the previous tail under the same
    # head), a head not below the previous head. Every training target keeps it, so this only
    # removes mass from endpoints the tokenizer never writes
    pointer_order: bool = True
    # > 0: each anchor comes with up to this many neighbours (the
    # anchors a mesh edge joins it to, tokenizer.anchor_neighbours), and at a tail's coordinates
    # the neighbours of its head's anchor get a learned score bias per coordinate (every artist
    # seam segment is a mesh edge); 0: off
    anchor_adjacent: int = 12
    anchor_adjacent_init: float = 2.0  # the bias at init, in nats
    # the copy head's score tensors are (B, T, candidates): computed in chunks of this many
    # positions (recomputed in the backward pass) so that paper-length windows fit in memory
    pointer_chunk: int = 2048

    def __post_init__(self) -> None:
        self.shortening = tuple(int(k) for k in self.shortening)
        self.pre = tuple(int(n) for n in self.pre)
        self.post = tuple(int(n) for n in self.post)
        if not (len(self.pre) == len(self.post) == len(self.shortening)):
            raise ValueError("DecoderConfig: pre, post and shortening must have one entry per level")
        if any(k < 2 for k in self.shortening):
            raise ValueError(f"DecoderConfig.shortening factors must be >= 2, got {self.shortening}")
        if any(n < 0 for n in self.pre + self.post) or self.mid < 1:
            raise ValueError("DecoderConfig: layer counts must be >= 0 and mid >= 1")
        for name in ("width", "n_heads", "head_dim", "max_positions", "vocab_size"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"DecoderConfig.{name} must be > 0")
        if self.head_dim % 2:
            raise ValueError("DecoderConfig.head_dim must be even (rotary positions)")
        if self.n_r_tokens < 0 or self.mlp_ratio <= 0 or self.n_slots < 0:
            raise ValueError("DecoderConfig: n_r_tokens >= 0, mlp_ratio > 0, n_slots >= 0")
        self.pointer = bool(self.pointer)
        if self.value_freqs < 0 or self.pointer_dim < 1:
            raise ValueError("DecoderConfig: value_freqs >= 0 and pointer_dim >= 1")
        self.anchor_pointer = bool(self.anchor_pointer)
        if self.anchor_pointer and not self.pointer:
            raise ValueError("DecoderConfig.anchor_pointer needs pointer")
        if self.anchor_radius < 0 or self.anchor_freqs < 0 or self.anchor_max < 1:
            raise ValueError("DecoderConfig: anchor_radius >= 0, anchor_freqs >= 0, anchor_max >= 1")
        if self.anchor_adjacent < 0 or (self.anchor_adjacent and not self.anchor_pointer):
            raise ValueError("DecoderConfig.anchor_adjacent >= 0, and > 0 only with anchor_pointer")
        if self.anchor_match < 0 or self.pointer_chunk < 1 or not self.anchor_sigma > 0:
            raise ValueError("DecoderConfig: anchor_match >= 0, pointer_chunk >= 1 and anchor_sigma > 0")
        if self.pointer and (self.vocab_size < N_BINS + 1 or self.n_slots not in (0, 6)):
            raise ValueError("DecoderConfig.pointer needs the coordinate vocabulary (1024 bins first)")

    @property
    def n_layers(self) -> int:
        return sum(self.pre) + self.mid + sum(self.post)

    @property
    def group(self) -> int:
        """Tokens per position of the shortest level (6 for the paper's (3, 2))."""
        return math.prod(self.shortening) if self.shortening else 1


@dataclass
class ModelConfig:
    name: str = "paper"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            self.encoder = from_mapping(EncoderConfig, self.encoder, "model config encoder")
        if isinstance(self.decoder, dict):
            self.decoder = from_mapping(DecoderConfig, self.decoder, "model config decoder")

    def to_dict(self) -> dict:
        d = asdict(self)
        for key in ("shortening", "pre", "post"):
            d["decoder"][key] = list(d["decoder"][key])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        check_keys(d, ("name", "encoder", "decoder"), "model config")
        return cls(name=d.get("name", "custom"), encoder=dict(d["encoder"]), decoder=dict(d["decoder"]))
