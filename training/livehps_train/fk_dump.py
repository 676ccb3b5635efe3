"""Runs the torch body model on parameters from an npz and writes the results to an npz, for
the Rust-vs-Python cross-check (tests/body_fk_python.rs).

    python -m livehps_train.fk_dump MODEL.npz PARAMS.npz OUT.npz

PARAMS holds pose (N, 24, 3, 3), betas (N, 10), trans (N, 3), sixd (M, 6) and mats (M, 3, 3);
OUT holds joints, rotations, vertices, and sixd_to_matrix(sixd), matrix_to_sixd(mats),
matrix_to_axis_angle(mats), axis_angle_to_matrix(matrix_to_axis_angle(mats)).
"""

import sys

import numpy as np
import torch

from livehps_train import body


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    model = body.BodyModel(argv[0])
    p = np.load(argv[1])
    t = {k: torch.from_numpy(p[k].astype(np.float32)) for k in p.files}
    with torch.no_grad():
        out = model(t["pose"], t["betas"], t["trans"], with_vertices=True)
        aa = body.matrix_to_axis_angle(t["mats"])
        res = {
            "joints": out["joints"],
            "rotations": out["rotations"],
            "vertices": out["vertices"],
            "sixd_to_matrix": body.sixd_to_matrix(t["sixd"]),
            "matrix_to_sixd": body.matrix_to_sixd(t["mats"]),
            "matrix_to_axis_angle": aa,
            "axis_angle_to_matrix": body.axis_angle_to_matrix(aa),
        }
    np.savez(argv[2], **{k: v.numpy().astype(np.float32) for k, v in res.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
