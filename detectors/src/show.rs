//! Seeing inside an evolved detector: its active graph as Graphviz DOT, and a strip of every
//! active step's image on one input. Readable programs are CGP-IP's point; these make them so.

use crate::picture::label;
use cgp::functions::INPUT_NAMES;
use cgp::{Genome, Plane, Program, Source};
use opencv::core::{self, Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use std::collections::BTreeSet;
use std::fmt::Write;

fn params_text(program: &Program, k: usize) -> String {
    let step = &program.steps[k];
    let p = step.params;
    let read = step.function.canonical(cgp::Params {
        real: 1.0,
        i0: 1,
        i1: 1,
        freq: 1.0,
        orient: 1.0,
    });
    let mut parts = Vec::new();
    if read.real != 0.0 {
        parts.push(format!("real={:.3}", p.real));
    }
    if read.i0 != 0 {
        parts.push(format!("i0={}", p.i0));
    }
    if read.i1 != 0 {
        parts.push(format!("i1={}", p.i1));
    }
    if read.freq != 0.0 {
        parts.push(format!("freq={:.2}", p.freq));
    }
    if read.orient != 0.0 {
        parts.push(format!("orient={:.2}", p.orient));
    }
    parts.join(" ")
}

fn source_id(s: Source) -> String {
    match s {
        Source::Input(c) => format!("in_{}", INPUT_NAMES[c]),
        Source::Node(j) => format!("n{j}"),
    }
}

/// The active program step by step, in evaluation order: `node 4 = gauss(G) i0=3`, and last
/// which image becomes the mask.
pub fn program_listing(genome: &Genome) -> Vec<String> {
    let program = Program::compile(genome);
    let name = |s: Source| match s {
        Source::Input(c) => INPUT_NAMES[c].to_string(),
        Source::Node(j) => format!("node {j}"),
    };
    let mut lines: Vec<String> = program
        .steps
        .iter()
        .enumerate()
        .map(|(k, step)| {
            let args: Vec<String> = step.sources[..step.function.arity()]
                .iter()
                .map(|s| name(*s))
                .collect();
            format!(
                "node {} = {}({}) {}",
                step.node,
                step.function.name(),
                args.join(", "),
                params_text(&program, k)
            )
            .trim_end()
            .to_string()
        })
        .collect();
    lines.push(format!("mask = {} > 127", name(program.output)));
    lines
}

/// The active graph in DOT: inputs as ellipses, steps as boxes with their parameters, the output
/// as a double box feeding the mask.
pub fn graph_dot(genome: &Genome, title: &str) -> String {
    let program = Program::compile(genome);
    let mut dot = String::new();
    writeln!(dot, "digraph detector {{").unwrap();
    writeln!(
        dot,
        "  rankdir=LR; label=\"{}\"; labelloc=t; node [fontname=\"Helvetica\"];",
        title.replace('"', "'")
    )
    .unwrap();
    let mut inputs = BTreeSet::new();
    for step in &program.steps {
        inputs.extend(
            step.sources[..step.function.arity()]
                .iter()
                .filter_map(|s| match s {
                    Source::Input(c) => Some(*c),
                    Source::Node(_) => None,
                }),
        );
    }
    if let Source::Input(c) = program.output {
        inputs.insert(c);
    }
    for c in inputs {
        writeln!(
            dot,
            "  in_{0} [shape=ellipse, style=filled, fillcolor=\"#e8f0ff\", label=\"{0}\"];",
            INPUT_NAMES[c]
        )
        .unwrap();
    }
    for (k, step) in program.steps.iter().enumerate() {
        let shape = if program.output == Source::Node(step.node) {
            "doubleoctagon"
        } else {
            "box"
        };
        writeln!(
            dot,
            "  n{} [shape={shape}, label=\"node {}: {}\\n{}\"];",
            step.node,
            step.node,
            step.function.name(),
            params_text(&program, k)
        )
        .unwrap();
        for (i, s) in step.sources[..step.function.arity()].iter().enumerate() {
            let port = if step.function.arity() == 2 {
                format!(" [label=\"{}\"]", ["a", "b"][i])
            } else {
                String::new()
            };
            writeln!(dot, "  {} -> n{}{port};", source_id(*s), step.node).unwrap();
        }
    }
    writeln!(dot, "  mask [shape=note, label=\"mask\\n(> 127)\"];").unwrap();
    writeln!(dot, "  {} -> mask;", source_id(program.output)).unwrap();
    writeln!(dot, "}}").unwrap();
    dot
}

/// A strip of tiles: the input image, each active step's image in evaluation order (labelled
/// with node, function and parameters), and the final mask.
pub fn node_strip(genome: &Genome, bgr: &Mat, inputs: &[Plane]) -> opencv::Result<Mat> {
    let program = Program::compile(genome);
    let images = program.run(inputs, None);
    let mask = program.mask(inputs);
    let mut tiles: Vec<(String, String, Mat)> =
        vec![("input".into(), String::new(), bgr.try_clone()?)];
    let grey_to_bgr = |m: &Mat| -> opencv::Result<Mat> {
        let mut out = Mat::default();
        imgproc::cvt_color(m, &mut out, imgproc::COLOR_GRAY2BGR, 0)?;
        Ok(out)
    };
    for (k, step) in program.steps.iter().enumerate() {
        let img = images[step.node]
            .as_ref()
            .expect("active steps are computed")
            .mat();
        let srcs: Vec<String> = step.sources[..step.function.arity()]
            .iter()
            .map(|&s| source_id(s))
            .collect();
        tiles.push((
            format!(
                "n{} {}({})",
                step.node,
                step.function.name(),
                srcs.join(",")
            ),
            params_text(&program, k),
            grey_to_bgr(img)?,
        ));
    }
    tiles.push(("mask".into(), String::new(), grey_to_bgr(&mask)?));

    let (w, h) = (bgr.cols().max(160), bgr.rows());
    let caption = 30;
    let columns = tiles.len().min(6) as i32;
    let rows = (tiles.len() as i32 + columns - 1) / columns;
    let mut sheet = Mat::new_rows_cols_with_default(
        rows * (h + caption + 4) + 4,
        columns * (w + 4) + 4,
        core::CV_8UC3,
        Scalar::all(30.0),
    )?;
    for (i, (name, params, img)) in tiles.iter().enumerate() {
        let (col, row) = (i as i32 % columns, i as i32 / columns);
        let (x0, y0) = (4 + col * (w + 4), 4 + row * (h + caption + 4));
        let mut dst = sheet.roi_mut(Rect::new(x0, y0 + caption, img.cols(), img.rows()))?;
        img.copy_to(&mut dst)?;
        label(&mut sheet, name, Point::new(x0 + 2, y0 + 12), 0.38)?;
        label(&mut sheet, params, Point::new(x0 + 2, y0 + 26), 0.33)?;
    }
    Ok(sheet)
}
