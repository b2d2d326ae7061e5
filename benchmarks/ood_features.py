"""Can the encoder's features tell unfamiliar ground from familiar ground? (issue 21, docs/landing.md)

    python benchmarks/ood_features.py --model runs/lodo/best.pt --fit semantic_drone,midair --unfamiliar aeroscapes

A feature-density out-of-distribution score, the classic alternative to disagreement checks (Mahalanobis
distance to a Gaussian of training features, Lee et al. 2018; PaDiM 2020; or the distance to the nearest
training feature, Sun et al. 2022), per 32x32 patch of the working image: features of the encoder's stride-32
map ("s32") or of it with the stride-16 map averaged onto its grid ("cat"). Fitted on `--photos` training photos
of each `--fit` dataset; scored on the validation photos of the `--fit` datasets (familiar) and of the
`--unfamiliar` datasets. Prints, per feature and score, the AUROC of familiar vs unfamiliar patches (0.5 =
cannot tell them apart) and the share of unfamiliar patches beyond the 99th percentile of the familiar ones
(what a threshold calibrated on familiar ground would refuse).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def auroc(familiar: np.ndarray, unfamiliar: np.ndarray) -> float:
    """Probability that an unfamiliar score exceeds a familiar one (ties count half): the Mann-Whitney AUROC."""
    from scipy.stats import rankdata

    r = rankdata(np.concatenate([familiar, unfamiliar]))
    n0, n1 = len(familiar), len(unfamiliar)
    return float((r[n0:].sum() - n1 * (n1 + 1) / 2) / (n0 * n1))


def gaussian_score(train: np.ndarray, shrinkage: float):
    """Squared Mahalanobis distance to a Gaussian of `train` (N, C), covariance shrunk to its mean variance."""
    mu = train.mean(0)
    cov = np.cov(train.T)
    c = len(mu)
    prec = np.linalg.inv((1 - shrinkage) * cov + shrinkage * np.trace(cov) / c * np.eye(c))
    return lambda x: np.einsum("ij,jk,ik->i", x - mu, prec, x - mu)


def nearest_score(train: np.ndarray, k: int, bank: int = 20000, seed: int = 0):
    """Minus the cosine similarity to the k-th nearest of (at most `bank`) training features."""
    t = train / np.linalg.norm(train, axis=1, keepdims=True)
    t = t[np.random.default_rng(seed).choice(len(t), min(len(t), bank), replace=False)]
    return lambda x: -np.sort((x / np.linalg.norm(x, axis=1, keepdims=True)) @ t.T, axis=1)[:, -k]


def main() -> None:
    import torch
    import torch.nn.functional as F

    from safeland.training.datasets import create_reader
    from safeland.static.predictor import Predictor
    from safeland.io import read_image
    from safeland.models import load_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    ap.add_argument("--fit", default="semantic_drone", help="datasets the model knows (their train and val splits)")
    ap.add_argument("--unfamiliar", default="aeroscapes", help="datasets scored as unfamiliar (their val split)")
    ap.add_argument("--photos", type=int, default=60, help="photos per dataset and split, spread evenly")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    pred = Predictor.load(args.model, threads=args.threads)
    net = load_model(args.model).float().eval()
    norm = net.normalization["image"]  # what the model's forward does to its input first
    mean, std = (torch.tensor(norm[k]).view(1, 3, 1, 1) for k in ("mean", "std"))

    def features(rgb):
        x = pred.working_image(rgb)
        x = torch.from_numpy(np.pad(x, ((0, 0), (0, -x.shape[1] % 32), (0, -x.shape[2] % 32)), mode="reflect")[None])
        with torch.inference_mode():
            *_, f16, f32 = net.rgb_encoder((x - mean) / std)
        both = {"s32": f32[0], "cat": torch.cat([F.avg_pool2d(f16, 2), f32], dim=1)[0]}
        return {k: v.reshape(v.shape[0], -1).T.numpy() for k, v in both.items()}

    def collect(names, split):
        out = {"s32": [], "cat": []}
        for ds in names.split(","):
            samples = create_reader(ds, Path(args.data) / ds).samples(split)
            for i in np.unique(np.linspace(0, len(samples) - 1, min(args.photos, len(samples))).round().astype(int)):
                for k, v in features(read_image(samples[i].image_path)).items():
                    out[k].append(v)
        return {k: np.concatenate(v) for k, v in out.items()}

    train, familiar, unfamiliar = collect(args.fit, "train"), collect(args.fit, "val"), collect(args.unfamiliar, "val")
    print(f"patches: {len(train['s32'])} training, {len(familiar['s32'])} familiar validation, "
          f"{len(unfamiliar['s32'])} unfamiliar ({args.model}; fit {args.fit}; unfamiliar {args.unfamiliar})")
    for name in ("s32", "cat"):
        for label, score in (("gaussian, shrinkage 0.05", gaussian_score(train[name], 0.05)),
                             ("gaussian, shrinkage 0.5", gaussian_score(train[name], 0.5)),
                             ("nearest neighbour, k=1", nearest_score(train[name], 1)),
                             ("nearest neighbour, k=10", nearest_score(train[name], 10))):
            a, b = score(familiar[name]), score(unfamiliar[name])
            print(f"{name:4} {label:26} AUROC {auroc(a, b):.3f}   unfamiliar patches beyond the familiar 99th "
                  f"percentile: {(b > np.quantile(a, 0.99)).mean():.3f}")


if __name__ == "__main__":
    main()
