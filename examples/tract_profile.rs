//! Where tract spends its time: `cargo run --release --example tract_profile -- MODEL.onnx
//! [BATCH]`. Pins every input to its concrete shape (dynamic axes get BATCH), optimises, runs
//! a few times, and prints thread CPU time per op kind and the slowest nodes.

use livehps::cputime::thread_cpu_s;
use std::collections::HashMap;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

fn main() -> TractResult<()> {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else {
        eprintln!("usage: tract_profile MODEL.onnx [BATCH]");
        std::process::exit(2);
    };
    let batch: usize = args.next().and_then(|b| b.parse().ok()).unwrap_or(1);
    let mut model = tract_onnx::onnx().model_for_path(&path)?;
    let n_in = model.input_outlets()?.len();
    let mut inputs = tvec![];
    for i in 0..n_in {
        let fact = model.input_fact(i)?.clone();
        let shape: Vec<usize> = fact
            .shape
            .dims()
            .map(|d| {
                d.concretize()
                    .and_then(|t| t.to_i64().ok())
                    .map(|v| v as usize)
                    .unwrap_or(batch)
            })
            .collect();
        println!("input {i}: {shape:?}");
        model = model.with_input_fact(i, f32::fact(&shape).into())?;
        let t = Tensor::from_shape(
            &shape,
            &(0..shape.iter().product::<usize>())
                .map(|k| ((k % 17) as f32 - 8.0) * 0.02)
                .collect::<Vec<_>>(),
        )?;
        inputs.push(t.into_tvalue());
    }
    let t0 = thread_cpu_s();
    let typed = model.into_optimized()?;
    println!(
        "optimise: {:.1} s, {} nodes",
        thread_cpu_s() - t0,
        typed.nodes().len()
    );
    let plan = typed.into_runnable()?;
    let mut state = plan.spawn()?;
    let runs = 10;
    let mut per_node: HashMap<usize, f64> = HashMap::new();
    let mut total = 0.0;
    for r in 0..runs + 2 {
        let t0 = thread_cpu_s();
        let mut times: Vec<(usize, f64)> = Vec::new();
        state.run_plan_with_eval(inputs.clone(), |ctx, st, node, inp| {
            let t = thread_cpu_s();
            let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inp);
            times.push((node.id, thread_cpu_s() - t));
            out
        })?;
        if r >= 2 {
            total += thread_cpu_s() - t0;
            for (id, t) in times {
                *per_node.entry(id).or_default() += t;
            }
        }
    }
    let g = plan.model();
    let mut by_op: HashMap<String, (f64, usize)> = HashMap::new();
    for (&id, &t) in &per_node {
        let e = by_op.entry(g.node(id).op().name().to_string()).or_default();
        e.0 += t;
        e.1 += 1;
    }
    println!(
        "total {:.2} ms per run (batch {batch})",
        total * 1e3 / runs as f64
    );
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    for (op, (t, n)) in ops.iter().take(20) {
        println!("{:>8.3} ms {:>4} x {op}", t * 1e3 / runs as f64, n);
    }
    let mut nodes: Vec<_> = per_node.into_iter().collect();
    nodes.sort_by(|a, b| b.1.total_cmp(&a.1));
    println!("slowest nodes:");
    for (id, t) in nodes.iter().take(25) {
        let n = g.node(*id);
        let facts: Vec<String> = n.outputs.iter().map(|o| format!("{:?}", o.fact)).collect();
        let ins: Vec<String> = n
            .inputs
            .iter()
            .map(|i| format!("{:?}", g.outlet_fact(*i).map(|f| f.shape.clone())))
            .collect();
        let info = n.op().info().unwrap_or_default().join("; ");
        println!(
            "{:>8.3} ms {} {} [{info}] {} -> {}",
            t * 1e3 / runs as f64,
            n.name,
            n.op().name(),
            ins.join(", "),
            facts.join(", ")
        );
    }
    Ok(())
}
