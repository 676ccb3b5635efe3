#!/usr/bin/env python3
"""Builds models/body/open-body.npz, an open body model in SMPL's data layout, from Anny.

Dev-only: needs the `anny` package (and torch, roma, warp-lang) and scipy, installed in the separate
venv .venv-anny (see models/body/README.md). The output file is committed, so neither CI
nor the daemon needs any of this.

What it does, deterministically (seeded; float64 throughout, float32 on disk):
  1. Samples adult Anny phenotypes (gender, age 18-70, muscle, weight, height, proportions).
  2. Poses each sample's A-pose rest mesh into SMPL's T-pose with our own linear blend
     skinning on Anny's 104-bone rig: upper arm, forearm and hand rotated to point straight
     out sideways, palms down; legs, spine and head as Anny has them.
  3. Converts to SMPL's frame: Y-up, metres, facing +Z (Anny is Z-up facing -Y, so
     (x, y, z)_anny -> (x, z, -y)), the sample's pelvis joint at the origin.
  4. PCA over the samples' vertices: mean = v_template, 10 components scaled by their standard
     deviations = shapedirs, so betas ~ N(0, 1). Component signs are fixed so that +beta0 is
     taller.
  5. The 24 SMPL joints are the heads of chosen Anny bones (BONE_OF_JOINT). Joints are fit
     as an affine function of betas over the samples (least squares in PCA space), and
     J_regressor is solved, row by row, over the vertices around each joint, so that it
     reproduces that affine function exactly: J_regressor @ (v_template + shapedirs @ betas)
     = J(betas) for every betas (see solve_regressor).
  6. Skin weights: Anny's per-bone weights summed onto the SMPL joint each bone belongs to.
  7. posedirs are zero (no pose correctives); faces are Anny's triangles.

Usage: .venv-anny/bin/python training/tools/build_body_model.py [--out PATH] [--samples N]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import zipfile
from pathlib import Path

import numpy as np

# SMPL joint -> the Anny bone whose head is the joint.
SMPL_JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
BONE_OF_JOINT = [
    "root", "upperleg01.L", "upperleg01.R", "spine04", "lowerleg01.L", "lowerleg01.R",
    "spine03", "foot.L", "foot.R", "spine02", "toe3-1.L", "toe3-1.R", "neck01",
    "clavicle.L", "clavicle.R", "head", "upperarm01.L", "upperarm01.R", "lowerarm01.L",
    "lowerarm01.R", "wrist.L", "wrist.R", "finger3-1.L", "finger3-1.R",
]


def smpl_joint_of_bone(label: str) -> int:
    """The SMPL joint whose rotation moves Anny bone `label` (which segment it lies in)."""
    side = None
    base = label
    if label.endswith(".L") or label.endswith(".R"):
        base, side = label[:-2], label[-1]
    lr = (lambda l, r: l if side == "L" else r)
    if base in ("root", "pelvis", "spine05"):
        return 0
    if base == "spine04":
        return 3
    if base == "spine03":
        return 6
    if base in ("spine02", "spine01"):
        return 9
    if base in ("upperleg01", "upperleg02"):
        return lr(1, 2)
    if base in ("lowerleg01", "lowerleg02"):
        return lr(4, 5)
    if base == "foot":
        return lr(7, 8)
    if base.startswith("toe"):
        return lr(10, 11)
    if base in ("neck01", "neck02", "neck03"):
        return 12
    if base in ("head", "eye", "jaw") or base.startswith("tongue"):
        return 15
    if base in ("clavicle", "shoulder01"):
        return lr(13, 14)
    if base in ("upperarm01", "upperarm02"):
        return lr(16, 17)
    if base in ("lowerarm01", "lowerarm02"):
        return lr(18, 19)
    if base == "wrist" or base.startswith("metacarpal"):
        return lr(20, 21)
    if base.startswith("finger"):
        return lr(22, 23)
    raise ValueError(f"Anny bone {label!r} has no SMPL joint")


# The height phenotype of the samples: the population's deviation times HEIGHT_SPREAD, its mean
# plus HEIGHT_SHIFT (about 1 m per unit), so that beta0 = -2..2 spans about 1.5 to 2.0 m.
HEIGHT_SPREAD = 1.3
HEIGHT_SHIFT = 0.05

# Anny (Z-up, facing -Y) -> SMPL (Y-up, facing +Z): a proper rotation, x stays (left = +x).
ANNY_TO_SMPL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) turning directions a onto b (..., 3) by the smallest angle."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)[..., None, None]
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + k + k @ k / (1.0 + c)


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) about unit axes (N, 3) by angles (N,)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    t = 1 - c
    return np.stack([
        np.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
        np.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
        np.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1),
    ], -2)


def load_anny():
    import torch
    import anny

    torch.set_grad_enabled(False)
    model = anny.Anny()
    return model


def sample_phenotypes(model, n: int, seed: int):
    """Adult phenotypes: Anny's WHO-calibrated conditional distributions for weight, muscle
    and proportions at a uniform morphological age of 18-70, uniform gender, and a height
    phenotype spread a little wider and taller than the population's (HEIGHT_SPREAD,
    HEIGHT_SHIFT), so the shape space covers short and tall adults."""
    import torch
    from anny.shape_distribution import SimpleShapeDistribution

    torch.manual_seed(seed)
    age_dist = torch.distributions.Uniform(
        torch.tensor(18.0, dtype=torch.float64), torch.tensor(70.0, dtype=torch.float64))
    dist = SimpleShapeDistribution(model, morphological_age_distribution=age_dist)
    _, ph = dist.sample(n)
    h = ph["height"]
    ph["height"] = (h.mean() + HEIGHT_SHIFT + HEIGHT_SPREAD * (h - h.mean())).clamp(0.0, 1.0)
    return ph


def rest_models(model, ph):
    """A-pose rest vertices (N, V, 3) and bone heads (N, B, 3), Anny's frame."""
    import torch

    labels = model.phenotype_labels
    pp = torch.stack([ph[k] for k in labels], dim=1)
    n = pp.shape[0]
    lc = torch.zeros((n, len(model.local_change_labels)), dtype=model.dtype)
    fa = torch.zeros((n, len(model.facial_action_labels)), dtype=model.dtype)
    coeffs = model._get_phenotype_blendshape_coefficients(pp, lc, fa)
    out = model.get_rest_model(coeffs)
    return out["rest_vertices"].numpy(), out["rest_bone_heads"].numpy()


def t_pose(verts, heads, labels, parents, w_dense):
    """Poses A-pose samples into a T-pose by LBS on Anny's rig. verts (N,V,3), heads (N,B,3),
    w_dense (V,B). Returns posed vertices and posed bone heads."""
    n, nb = heads.shape[0], heads.shape[1]
    idx = {l: i for i, l in enumerate(labels)}
    glob = np.broadcast_to(np.eye(3), (n, nb, 3, 3)).copy()
    # Which bones get an explicit global rotation (others inherit their parent's).
    explicit = {}
    for side, sx in (("L", 1.0), ("R", -1.0)):
        out = np.array([sx, 0.0, 0.0])
        ua, la, wr = idx[f"upperarm01.{side}"], idx[f"lowerarm01.{side}"], idx[f"wrist.{side}"]
        f2, f3, f5 = idx[f"finger2-1.{side}"], idx[f"finger3-1.{side}"], idx[f"finger5-1.{side}"]
        up = shortest_arc(heads[:, la] - heads[:, ua], np.broadcast_to(out, (n, 3)))
        fore = shortest_arc(heads[:, wr] - heads[:, la], np.broadcast_to(out, (n, 3)))
        hand = shortest_arc(heads[:, f3] - heads[:, wr], np.broadcast_to(out, (n, 3)))
        # Palm down: twist the hand about the arm axis so that the knuckle line (index ->
        # little finger) is horizontal and points backwards (+y in Anny); the forearm
        # bones take the same twist in thirds so that LBS does not collapse the wrist.
        k = np.einsum("nij,nj->ni", hand, heads[:, f5] - heads[:, f2])
        k[:, 0] = 0.0
        ang = np.arctan2(k[:, 2], k[:, 1])  # angle from +y towards +z
        axis = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3))
        twist = lambda frac: axis_rotation(axis, -frac * ang)
        explicit[ua] = up
        explicit[la] = twist(1 / 3) @ fore
        explicit[idx[f"lowerarm02.{side}"]] = twist(2 / 3) @ fore
        explicit[wr] = twist(1.0) @ hand
    for b in range(nb):
        p = parents[b]
        if b in explicit:
            glob[:, b] = explicit[b]
        elif p >= 0:
            glob[:, b] = glob[:, p]
    posed_heads = np.empty_like(heads)
    for b in range(nb):
        p = parents[b]
        if p < 0:
            posed_heads[:, b] = heads[:, b]
        else:
            posed_heads[:, b] = posed_heads[:, p] + np.einsum(
                "nij,nj->ni", glob[:, p], heads[:, b] - heads[:, p])
    # Skinning: v = sum_b w_b (G_b (v - h_b) + P_b), only over bones that have weights.
    posed = np.zeros_like(verts)
    for b in np.nonzero(w_dense.sum(0) > 0)[0]:
        wb = w_dense[:, b]
        nz = wb > 0
        local = verts[:, nz] - heads[:, b, None]
        moved = np.einsum("nij,nvj->nvi", glob[:, b], local) + posed_heads[:, b, None]
        posed[:, nz] += wb[None, nz, None] * moved
    return posed, posed_heads


def solve_regressor(v_template, shapedirs, j_affine, j_dirs, support_k=1000, lower=-0.1):
    """J_regressor (24, V) that reproduces J(betas) = j_affine + j_dirs @ betas for every
    betas: per joint, 34 linear equations on its weights (x, y, z of the template and of each
    of the 10 shape directions, and the weights summing to 1), over the support_k template
    vertices nearest the joint. A bounded least-squares solve (weights in [lower, 1], a tiny
    pull towards a Gaussian-weighted local average) finds a local, nearly non-negative
    solution; a final minimum-norm step removes the remaining residual, so the equations hold
    to round-off. (Non-negative weights alone cannot: the hip and knee joints are off by up
    to 12 mm then; unbounded minimum-norm weights swing to +-2.)"""
    from scipy.optimize import lsq_linear

    nv = v_template.shape[0]
    nj = j_affine.shape[0]
    reg = np.zeros((nj, nv))
    for j in range(nj):
        d = np.linalg.norm(v_template - j_affine[j], axis=1)
        sup = np.argsort(d, kind="stable")[:support_k]
        sigma = max(d[sup].max() / 2.0, 1e-3)
        w0 = np.exp(-0.5 * (d[sup] / sigma) ** 2)
        w0 /= w0.sum()
        a = [v_template[sup, c] for c in range(3)]
        b = [j_affine[j, c] for c in range(3)]
        for k in range(shapedirs.shape[2]):
            for c in range(3):
                a.append(shapedirs[sup, c, k])
                b.append(j_dirs[j, c, k])
        a.append(np.ones(len(sup)))
        b.append(1.0)
        a = np.stack(a)
        b = np.array(b)
        lam = 1e-5  # sqrt of the pull's weight
        res = lsq_linear(
            np.concatenate([a, lam * np.eye(len(sup))]),
            np.concatenate([b, lam * w0]),
            bounds=(lower, 1.0),
            method="bvls",
        )
        w = res.x
        delta, *_ = np.linalg.lstsq(a, b - a @ w, rcond=None)
        reg[j, sup] = w + delta
    return reg


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed, but with fixed zip timestamps so the bytes are reproducible."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue(), compresslevel=9)


def build(samples: int, seed: int):
    model = load_anny()
    labels = list(model.bone_labels)
    parents = [int(p) for p in model.bone_parents]
    assert all(p < i for i, p in enumerate(parents)), "Anny bones must come after parents"
    nv = model.template_vertices.shape[0]
    nb = len(labels)
    w_dense = np.zeros((nv, nb))
    wi = model.vertex_bone_indices.numpy()
    ww = model.vertex_bone_weights.numpy()
    for s in range(wi.shape[1]):
        np.add.at(w_dense, (np.arange(nv), wi[:, s]), ww[:, s])
    faces = model.faces.numpy() if hasattr(model.faces, "numpy") else np.asarray(model.faces)
    assert faces.shape[1] == 3, "expected a triangulated Anny topology"

    ph = sample_phenotypes(model, samples, seed)
    joint_bones = [labels.index(b) for b in BONE_OF_JOINT]
    all_v, all_j = [], []
    chunk = 100
    for s in range(0, samples, chunk):
        sub = {k: v[s:s + chunk] for k, v in ph.items()}
        verts, heads = rest_models(model, sub)
        posed, posed_heads = t_pose(verts, heads, labels, parents, w_dense)
        joints = posed_heads[:, joint_bones]
        root = joints[:, :1]
        all_v.append((posed - root) @ ANNY_TO_SMPL.T)
        all_j.append((joints - root) @ ANNY_TO_SMPL.T)
        print(f"  posed {s + len(posed)}/{samples}", file=sys.stderr, flush=True)
    verts = np.concatenate(all_v)  # (N, V, 3)
    joints = np.concatenate(all_j)  # (N, 24, 3)

    # PCA of the vertices.
    x = verts.reshape(samples, -1)
    mean = x.mean(0)
    u, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    std = s / np.sqrt(samples - 1)
    comps = vt[:10]
    heights = verts[:, :, 1].max(1) - verts[:, :, 1].min(1)
    betas_all = (x - mean) @ comps.T / std[:10]
    for k in range(10):
        # Deterministic signs: beta0 correlates positively with height, the others have
        # their largest-magnitude coordinate positive.
        if k == 0:
            flip = np.corrcoef(betas_all[:, 0], heights)[0, 1] < 0
        else:
            flip = comps[k, np.argmax(np.abs(comps[k]))] < 0
        if flip:
            comps[k] *= -1
            betas_all[:, k] *= -1
    explained = (std[:10] ** 2).sum() / (std ** 2).sum()
    v_template = mean.reshape(nv, 3)
    shapedirs = (comps * std[:10, None]).T.reshape(nv, 3, 10)

    # Joints as an affine function of betas (least squares over the samples).
    design = np.concatenate([np.ones((samples, 1)), betas_all], axis=1)  # (N, 11)
    coef, *_ = np.linalg.lstsq(design, joints.reshape(samples, -1), rcond=None)
    j_affine = coef[0].reshape(24, 3)
    j_dirs = coef[1:].reshape(10, 24, 3).transpose(1, 2, 0)  # (24, 3, 10)
    fit = design @ coef
    joint_fit_err = np.linalg.norm((fit - joints.reshape(samples, -1)).reshape(samples, 24, 3), axis=2)

    reg = solve_regressor(v_template, shapedirs, j_affine, j_dirs)
    check = np.einsum("jv,vc->jc", reg, v_template) - j_affine
    check_dirs = np.einsum("jv,vck->jck", reg, shapedirs) - j_dirs

    # Skin weights onto SMPL joints.
    weights = np.zeros((nv, 24))
    for b, label in enumerate(labels):
        if w_dense[:, b].any():
            weights[:, smpl_joint_of_bone(label)] += w_dense[:, b]
    weights /= weights.sum(1, keepdims=True)

    kintree = np.array([SMPL_PARENTS, list(range(24))], dtype=np.int64)
    kintree[0, 0] = -1
    recon = (betas_all @ shapedirs.reshape(-1, 10).T + mean).reshape(samples, nv, 3)
    vert_err = np.linalg.norm(recon - verts, axis=2).mean(1)

    stats = dict(
        samples=samples,
        explained=explained,
        joint_fit_err_mean=float(joint_fit_err.mean()),
        joint_fit_err_max=float(joint_fit_err.max()),
        regressor_err=float(max(np.abs(check).max(), np.abs(check_dirs).max())),
        regressor_range=(float(reg.min()), float(reg.max())),
        vertex_recon_err_mean=float(vert_err.mean()),
        sample_heights=(float(heights.min()), float(heights.mean()), float(heights.max())),
    )
    arrays = {
        "v_template": v_template.astype(np.float32),
        "shapedirs": shapedirs.astype(np.float32),
        "posedirs": np.zeros((nv, 3, 207), np.float32),
        "J_regressor": reg.astype(np.float32),
        "weights": weights.astype(np.float32),
        "kintree_table": kintree,
        "f": faces.astype(np.int32),
        "joint_names": np.array(SMPL_JOINT_NAMES),
    }
    return arrays, stats


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    root = Path(__file__).resolve().parents[2]
    ap.add_argument("--out", type=Path, default=root / "models/body/open-body.npz")
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    arrays, stats = build(args.samples, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_npz(args.out, arrays)
    for k, v in stats.items():
        print(f"{k}: {v}")
    # Heights along beta0, the T-pose's vertical extent.
    v, sd = arrays["v_template"].astype(np.float64), arrays["shapedirs"].astype(np.float64)
    for b0 in (-2, -1, 0, 1, 2):
        y = v[:, 1] + sd[:, 1, 0] * b0
        print(f"height at beta0={b0:+d}: {y.max() - y.min():.3f} m")
    print(f"wrote {args.out} ({os.path.getsize(args.out) / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
