"""Rewrites of an exported graph into ops tract-onnx 0.23 runs fast, with identical math.

Measured in tract 0.23.10 (examples/tract_profile.rs, edge model, batch 1, 29 ms per window):
- `Softmax` over a short last axis costs ~0.45 us per row (three kernel calls per row): the
  spatial attention over 24 joints (3072 rows per block) took 9.3 ms in all.
- `ReduceMax` over a non-trailing axis walks the output element by element, slicing the input
  and building a kernel each time: the PointNet max-pool over 256 points took 2.3 ms.
Both become a `MaxPool` (tract's pooling is vectorised) plus element-wise ops:
- softmax(x, axis=-1) = exp(x - m) / sum(exp(x - m)), m = MaxPool over the axis;
- amax(x, axis=-2) on [..., P, C] = MaxPool with kernel [P, 1] on [N, 1, P, C].
Subtracting the row max keeps the softmax as stable as the fused op.
"""

from __future__ import annotations

import copy

import numpy as np


def _probe_shapes(model, names: list[str], feeds: dict[str, np.ndarray]) -> dict[str, list[int]]:
    """Concrete shapes of intermediate values: torch's exporter writes reshapes as Shape ops,
    so onnx's static shape inference leaves them unknown; running the graph once is exact."""
    import onnxruntime as ort
    from onnx import helper

    probe = copy.deepcopy(model)
    for n in names:
        probe.graph.output.append(helper.make_empty_tensor_value_info(n))
    sess = ort.InferenceSession(probe.SerializeToString(), providers=["CPUExecutionProvider"])
    outs = sess.run(names, feeds)
    return {n: list(o.shape) for n, o in zip(names, outs)}


def _axes(node) -> list[int] | None:
    for a in node.attribute:
        if a.name == "axes":
            return list(a.ints)
    return None


def _attr_i(node, name: str, default: int) -> int:
    for a in node.attribute:
        if a.name == name:
            return a.i
    return default


def rewrite_for_tract(model, feeds: dict[str, np.ndarray]):
    """Returns a copy of `model` (an onnx ModelProto) with every last-axis Softmax and every
    ReduceMax over axis -2 (keepdims 0) replaced as described above. `feeds` is one valid
    input (any values) used to learn the intermediate shapes; the rewritten graph keeps the
    original's dynamic axes because it reshapes with the input's own Shape."""
    from onnx import helper, numpy_helper

    m = copy.deepcopy(model)
    g = m.graph

    def is_softmax(n):
        return n.op_type == "Softmax"

    def is_pool(n):
        return n.op_type == "ReduceMax" and _axes(n) == [-2] and _attr_i(n, "keepdims", 1) == 0

    targets = [n.input[0] for n in g.node if is_softmax(n) or is_pool(n)]
    if not targets:
        return m
    shapes = _probe_shapes(m, targets, feeds)
    k = 0

    def const(vals) -> str:
        nonlocal k
        k += 1
        name = f"tract_rewrite/c{k}"
        g.initializer.append(numpy_helper.from_array(np.array(vals, np.int64), name))
        return name

    nodes = []
    for n in g.node:
        x = n.input[0] if n.input else None
        if is_softmax(n):
            s = shapes[x]
            axis = _attr_i(n, "axis", -1)
            if axis not in (-1, len(s) - 1):
                nodes.append(n)
                continue
            p, y, L = f"{n.name or n.output[0]}/tr", n.output[0], s[-1]
            nodes += [
                # Rows as the channels of one 1-D "image": MaxPool over the row's L values.
                helper.make_node("Reshape", [x, const([1, -1, L])], [p + "/rows"]),
                helper.make_node("MaxPool", [p + "/rows"], [p + "/rowmax"], kernel_shape=[L]),
                helper.make_node("Shape", [x], [p + "/shape"]),
                helper.make_node("Slice", [p + "/shape", const([0]), const([-1])], [p + "/lead"]),
                helper.make_node("Concat", [p + "/lead", const([1])], [p + "/mshape"], axis=0),
                helper.make_node("Reshape", [p + "/rowmax", p + "/mshape"], [p + "/max"]),
                helper.make_node("Sub", [x, p + "/max"], [p + "/shifted"]),
                helper.make_node("Exp", [p + "/shifted"], [p + "/exp"]),
                helper.make_node("ReduceSum", [p + "/exp", const([-1])], [p + "/sum"], keepdims=1),
                helper.make_node("Div", [p + "/exp", p + "/sum"], [y]),
            ]
        elif is_pool(n):
            s = shapes[x]
            p, y, P, C = f"{n.name}/tr", n.output[0], s[-2], s[-1]
            nodes += [
                helper.make_node("Reshape", [x, const([-1, 1, P, C])], [p + "/img"]),
                helper.make_node("MaxPool", [p + "/img"], [p + "/pooled"], kernel_shape=[P, 1]),
                helper.make_node("Shape", [x], [p + "/shape"]),
                helper.make_node("Slice", [p + "/shape", const([0]), const([-2])], [p + "/lead"]),
                helper.make_node("Concat", [p + "/lead", const([C])], [p + "/oshape"], axis=0),
                helper.make_node("Reshape", [p + "/pooled", p + "/oshape"], [y]),
            ]
        else:
            nodes.append(n)
    del g.node[:]
    g.node.extend(nodes)
    return m
