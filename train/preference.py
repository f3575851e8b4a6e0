"""Preference pairs and the DPO objective (issue 25): seams judged by the atlas they flatten to.

    seamgpt pairs BUILD -o PAIRS --limit 200                                   # infer/pairs.py writes them
    seamgpt train --objective dpo --data PAIRS --init-from train/weights/seamgpt-corpus.safetensors \\
        --config medium --out runs/dpo --max-steps 200

A pair is one mesh's condition (the point condition and anchors the model was given when it
sampled, stored as given, so training reads exactly what generation read) with two of the
model's own token sequences for it: `chosen`, the sample whose back-end cost was lowest, and
`rejected`, the highest. The DPO loss (Rafailov et al., 2023) against a frozen reference policy
(the imitation model the run starts from):

    z = beta * ((log p(chosen) - log p_ref(chosen)) - (log p(rejected) - log p_ref(rejected)))
    loss = -log sigmoid(z)  [+ sft_weight * the chosen sequence's mean token CE]

with log p a whole sequence's log-likelihood under teacher forcing (the latent at its posterior
mean, as generation reads it). Logged beside it: the pair accuracy (z > 0), the margin z / beta,
the per-token log-ratio to the reference on the pairs' tokens (`ref_kl`: a sample estimate of
KL(ref || policy), since the sequences are the reference's own samples), and the pairs' cost gap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
import torch.nn.functional as F

from seamgpt.tokenizer import PAD
from seamgpt.train.data import pad_anchors

# one row per mesh: the condition, the two sequences and how the back end scored them; the
# summary columns (everything but the arrays) are what infer/pairs.py's index.duckdb holds
PAIR_SCHEMA = pa.schema([
    pa.field("asset_id", pa.string(), nullable=False),
    pa.field("split", pa.string(), nullable=False),  # the build split the mesh is from
    pa.field("n_faces", pa.int32()),
    pa.field("n_vertices", pa.int32()),
    pa.field("r", pa.float64()),  # the length control the samples were drawn at
    pa.field("seed", pa.int64()),  # the condition's and the sampler's seed
    pa.field("points", pa.list_(pa.float32())),  # (N, 7) flattened
    pa.field("anchors", pa.list_(pa.float32())),  # (K, anchor_width) flattened; empty: none
    pa.field("anchor_width", pa.int32()),  # 3 (xyz) + the neighbour indices (train.generate.mesh_anchors)
    pa.field("chosen", pa.list_(pa.uint16())),
    pa.field("rejected", pa.list_(pa.uint16())),
    pa.field("chosen_cost", pa.float64()),
    pa.field("rejected_cost", pa.float64()),
    pa.field("gap", pa.float64()),  # rejected_cost - chosen_cost
    pa.field("chosen_distortion", pa.float64()),
    pa.field("rejected_distortion", pa.float64()),
    pa.field("chosen_charts", pa.int32()),
    pa.field("rejected_charts", pa.int32()),
    pa.field("chosen_seam", pa.float64()),  # seam length / sqrt(surface area)
    pa.field("rejected_seam", pa.float64()),
    pa.field("chosen_segments", pa.int32()),
    pa.field("rejected_segments", pa.int32()),
    pa.field("n_samples", pa.int32()),
    pa.field("n_valid", pa.int32()),
    pa.field("samples_json", pa.string()),  # every sample's score, for the index's samples table
])
ARRAY_COLUMNS = ("points", "anchors", "chosen", "rejected")


class PairSource:
    """The pairs of one split of a pairs folder (PAIRS/shards/*.parquet), read into memory
    (a pair is about 120 KB with the medium model's 4,096 points)."""

    def __init__(self, root: str | Path, split: str, *, missing_ok: bool = False) -> None:
        root = Path(root)
        files = sorted((root / "shards").glob("*.parquet")) if (root / "shards").is_dir() else []
        if not files and not missing_ok:
            raise ValueError(f"{root}: no pair shards (shards/*.parquet); make them with `seamgpt pairs BUILD -o {root}`")
        tables = []
        for f in files:
            try:
                names = set(pq.read_schema(f).names)
                if not {"chosen", "rejected", "points", "split"} <= names:
                    raise ValueError(f"{f}: not a pair shard (no chosen/rejected/points columns: a build's shards? "
                                     f"make pairs with `seamgpt pairs BUILD -o PAIRS` and train on PAIRS)")
                t = pq.read_table(f, schema=PAIR_SCHEMA)
            except (OSError, pa.ArrowException) as exc:
                raise ValueError(f"{f}: not a readable pair shard ({str(exc).splitlines()[0]})") from None
            tables.append(t.filter(pa.compute.equal(t["split"], split)))
        table = pa.concat_tables(tables) if tables else PAIR_SCHEMA.empty_table()
        self.root, self.split = root, split
        self.rows = table.to_pylist()
        if not self.rows and not missing_ok:
            splits = sorted({s for t in (pq.read_table(f, columns=["split"]) for f in files) for s in t["split"].to_pylist()})
            raise ValueError(f"{root}: no pairs in split {split!r} (the pairs hold {', '.join(splits) or 'none'}); "
                             f"pass --split / --set val_split=")
        for i, row in enumerate(self.rows):
            _check_pair(f"{root}: pair {i} ({row['asset_id']})", row)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> dict:
        return self.rows[i]


def _arr(v) -> np.ndarray:
    return np.asarray([] if v is None else v)


def _check_pair(where: str, row: dict) -> None:
    pts = _arr(row["points"])
    if len(pts) == 0 or len(pts) % 7 or not np.all(np.isfinite(pts)):
        raise ValueError(f"{where}: points are not a finite (N, 7) array")
    w = row["anchor_width"] or 0
    if len(_arr(row["anchors"])) and (w < 3 or len(_arr(row["anchors"])) % w):
        raise ValueError(f"{where}: anchors are not a (K, {w}) array")
    for k in ("chosen", "rejected"):
        if len(_arr(row[k])) < 2:
            raise ValueError(f"{where}: {k} holds fewer than two tokens")


def collate_pairs(rows: list[dict]) -> dict:
    """Rows -> one batch of 2B sequences: the B chosen first, then the B rejected, each with its
    pair's condition. tokens (2B, L) int64 PAD-padded, points (2B, N, 7), r (2B,), anchors
    (2B, K, 4 [+ D]) or absent, gap (B,)."""
    seqs = [np.asarray(r["chosen"], np.int64) for r in rows] + [np.asarray(r["rejected"], np.int64) for r in rows]
    length = max(len(s) for s in seqs)
    tokens = np.full((len(seqs), length), PAD, dtype=np.int64)
    for i, s in enumerate(seqs):
        tokens[i, : len(s)] = s
    pts = np.stack([np.asarray(r["points"], np.float32).reshape(-1, 7) for r in rows])
    out = {"tokens": torch.from_numpy(tokens), "points": torch.from_numpy(np.concatenate([pts, pts])),
           "r": torch.from_numpy(np.array([r["r"] for r in rows] * 2, dtype=np.float32)),
           "gap": torch.tensor([r["gap"] for r in rows], dtype=torch.float64)}
    if all(len(_arr(r["anchors"])) for r in rows):
        a = [np.asarray(r["anchors"], np.float32).reshape(-1, r["anchor_width"]) for r in rows]
        out["anchors"] = torch.from_numpy(pad_anchors(a + a))
    return out


class PairStream(torch.utils.data.Dataset):
    """Step -> its grad_accum micro-batches of `batch_size` pairs (this rank's share). The pairs
    are shuffled per epoch from (seed, epoch): a step's pairs are a function of the step alone,
    which is the whole data position a checkpoint keeps."""

    def __init__(self, source: PairSource, *, batch_size: int, grad_accum: int, seed: int = 0, rank: int = 0,
                 world: int = 1) -> None:
        if len(source) == 0:
            raise ValueError(f"{source.root}: split {source.split!r} holds no pairs")
        self.source, self.batch_size, self.grad_accum = source, batch_size, grad_accum
        self.seed, self.rank, self.world = seed, rank, world
        self._orders: dict[int, np.ndarray] = {}

    def _order(self, epoch: int) -> np.ndarray:
        if epoch not in self._orders:
            self._orders = {epoch: np.random.default_rng([self.seed, epoch, 25]).permutation(len(self.source))}
        return self._orders[epoch]

    def indices(self, step: int) -> list[list[int]]:
        per_step = self.batch_size * self.grad_accum * self.world
        n = len(self.source)
        base = step * per_step + self.rank * self.batch_size * self.grad_accum
        flat = [(base + j) for j in range(self.batch_size * self.grad_accum)]
        idx = [int(self._order(g // n)[g % n]) for g in flat]
        return [idx[m * self.batch_size : (m + 1) * self.batch_size] for m in range(self.grad_accum)]

    def __len__(self) -> int:
        return 2**62

    def __getitem__(self, step: int) -> list[dict]:
        return [collate_pairs([self.source[i] for i in micro]) for micro in self.indices(step)]

    def _shape(self) -> dict:
        return {"kind": "pairs", "pairs": len(self.source), "batch_size": self.batch_size,
                "grad_accum": self.grad_accum, "world": self.world, "seed": self.seed}

    def position(self, step: int) -> dict:
        return {**self._shape(), "step": int(step)}

    def restore(self, pos: dict) -> int:
        shape = {k: pos.get(k) for k in self._shape()}
        if shape != self._shape():
            raise ValueError(f"the checkpoint's pair stream ({shape}) is not this run's ({self._shape()}): "
                             f"resume on the same pairs, batch and world size")
        return int(pos["step"])


def sequence_logp(model, batch: dict, device) -> tuple[torch.Tensor, torch.Tensor]:
    """(log-likelihood of each sequence (2B,), its token count (2B,)) under teacher forcing, the
    latent at its posterior mean."""
    tok = batch["tokens"].to(device)
    a = batch.get("anchors")
    logits, _ = model(tok[:, :-1], batch["points"].to(device), batch["r"].to(device), sample=False,
                      anchors=None if a is None else a.to(device))
    target = tok[:, 1:]
    logp = torch.log_softmax(logits.float(), -1).gather(-1, target.clamp(min=0)[..., None]).squeeze(-1)
    real = target != PAD
    return (logp * real).sum(-1), real.sum(-1)


def dpo_loss(policy: torch.Tensor, reference: torch.Tensor, counts: torch.Tensor, beta: float,
             sft_weight: float = 0.0) -> tuple[torch.Tensor, dict]:
    """policy, reference: (2B,) sequence log-likelihoods, chosen first; counts (2B,) tokens.
    Returns (loss, metrics: dpo_loss, pair_acc, margin, ref_kl, chosen_ce)."""
    b = policy.shape[0] // 2
    ratio = policy - reference
    z = beta * (ratio[:b] - ratio[b:])
    dpo = -F.logsigmoid(z).mean()
    chosen_ce = (-policy[:b] / counts[:b].clamp(min=1)).mean()
    loss = dpo + sft_weight * chosen_ce if sft_weight else dpo
    with torch.no_grad():
        metrics = {"dpo_loss": float(dpo), "pair_acc": float((z > 0).float().mean()),
                   "margin": float((z / beta).mean()),
                   "ref_kl": float((reference - policy).sum() / counts.sum().clamp(min=1)),
                   "chosen_ce": float(chosen_ce)}
    return loss, metrics


def reference_model(cfg, path: str | Path, device):
    """The frozen reference policy: the model of `cfg` with the weights at `path`, in eval mode."""
    from seamgpt.train.checkpoint import load_checkpoint, load_weights
    from seamgpt.train.model import SeamGPT

    ref = SeamGPT(cfg.model).to(device)
    shapes = {k: tuple(v.shape) for k, v in ref.state_dict().items()}
    load_weights(ref, load_checkpoint(Path(path), weights_only=True, expect=shapes))
    ref.eval()
    for p in ref.parameters():
        p.requires_grad_(False)
    return ref


def dpo_step(policy, ref, micro: list[dict], device, amp, beta: float, sft_weight: float) -> tuple[dict, int]:
    """One step's gradients over its micro-batches; returns (mean metrics incl. score_gap, tokens)."""
    sums: dict[str, float] = {}
    tokens = 0
    for batch in micro:
        with torch.no_grad(), amp:
            ref_lp, _ = sequence_logp(ref, batch, device)
        with amp:
            lp, counts = sequence_logp(policy, batch, device)
        loss, m = dpo_loss(lp, ref_lp, counts, beta, sft_weight)
        (loss / len(micro)).backward()
        m["score_gap"] = float(batch["gap"].mean())
        for k, v in m.items():
            sums[k] = sums.get(k, 0.0) + v / len(micro)
        tokens += int(counts.sum())
    return sums, tokens


@torch.no_grad()
def dpo_validate(policy, ref, source: PairSource, device, amp, beta: float, *, n_pairs: int, batch_size: int) -> dict:
    """The DPO loss and pair accuracy over the first `n_pairs` pairs of `source` (all when 0)."""
    n = len(source) if not n_pairs else min(n_pairs, len(source))
    policy.eval()
    tot: dict[str, float] = {}
    for i in range(0, n, batch_size):
        batch = collate_pairs([source[j] for j in range(i, min(n, i + batch_size))])
        with amp:
            lp, counts = sequence_logp(policy, batch, device)
            ref_lp, _ = sequence_logp(ref, batch, device)
        _, m = dpo_loss(lp, ref_lp, counts, beta)
        k = len(batch["gap"])
        for key, v in m.items():
            tot[key] = tot.get(key, 0.0) + v * k
    policy.train()
    return {k: v / max(n, 1) for k, v in tot.items()}
