//! Writing an evolved detector as a self-contained Rust module.
//!
//! The module needs only the `opencv` crate. It holds the shared helpers and one function per
//! CGP function the detector uses, each with the body [`cgp::Function::source`] gives — the very
//! tokens the interpreter runs — then a `detect` function that calls them for the active steps in
//! evaluation order, one commented line per step. Bodies are formatted with `prettyplease`, since
//! `stringify!` gives one long line of tokens.

use cgp::functions::{Function, INPUT_NAMES, SHARED_SOURCE};
use cgp::{EvolvedDetector, Program, Source};
use std::collections::BTreeSet;
use std::fmt::Write;

/// What an exported module is called and how it describes itself.
pub struct ExportOptions<'a> {
    /// Where the detector came from, for the module's header (e.g. its file name).
    pub origin: &'a str,
    /// Name of the public function from a BGR image to a mask.
    pub function_name: &'a str,
}

impl Default for ExportOptions<'_> {
    fn default() -> Self {
        ExportOptions {
            origin: "an evolved detector",
            function_name: "detect",
        }
    }
}

fn format_items(source: &str) -> String {
    let file = syn::parse_file(source)
        .expect("exported source is valid Rust: it compiled as the interpreter");
    prettyplease::unparse(&file)
}

/// The Rust identifier of a CGP function's helper (`gaussian` → `cgp_gaussian`, so that no
/// function name clashes with a Rust keyword or an OpenCV module).
fn helper_name(f: Function) -> String {
    format!("cgp_{}", f.name())
}

fn input_var(channel: usize) -> String {
    format!("in_{}", INPUT_NAMES[channel].to_ascii_lowercase())
}

fn step_var(node: usize, f: Function) -> String {
    format!("n{node}_{}", f.name())
}

fn param_comment(f: Function, p: &cgp::Params) -> String {
    let all = [
        ("real", format!("{}", p.real)),
        ("i0", p.i0.to_string()),
        ("i1", p.i1.to_string()),
        ("freq", format!("{}", p.freq)),
        ("orient", format!("{}", p.orient)),
    ];
    let read = f.canonical(cgp::Params {
        real: 1.0,
        i0: 1,
        i1: 1,
        freq: 1.0,
        orient: 1.0,
    });
    let used = [
        read.real != 0.0,
        read.i0 != 0,
        read.i1 != 0,
        read.freq != 0.0,
        read.orient != 0.0,
    ];
    let shown: Vec<String> = all
        .iter()
        .zip(used)
        .filter(|(_, u)| *u)
        .map(|((n, v), _)| format!("{n} = {v}"))
        .collect();
    if shown.is_empty() {
        String::new()
    } else {
        format!(" ({})", shown.join(", "))
    }
}

/// The shared helpers and one function per CGP function the program uses, formatted.
fn helpers_source(program: &Program) -> String {
    let used: BTreeSet<Function> = program.steps.iter().map(|s| s.function).collect();
    let mut helpers = String::from(SHARED_SOURCE);
    for &f in &used {
        let body = f.source().expect("steps are pixel functions");
        write!(
            helpers,
            "\n#[allow(unused_variables)] pub fn {}(a: &opencv::core::Mat, b: &opencv::core::Mat, out: &mut opencv::core::Mat, p: &Params) -> opencv::Result<()> {{ #[allow(unused_imports)] use opencv::{{core, imgproc, prelude::*}}; {body}; Ok(()) }}",
            helper_name(f)
        )
        .expect("writing to a String");
    }
    format_items(&helpers)
}

/// The module's doc: where the detector came from, its run and its scores.
fn header(detector: &EvolvedDetector, program: &Program, options: &ExportOptions) -> String {
    let mut out = String::new();
    let scores = |s: &cgp::Scores| format!("MCC {:.3}, F1 {:.3}, IoU {:.3}", s.mcc, s.f1, s.iou);
    writeln!(
        out,
        "//! CGP-IP detector exported by evovis from {}.",
        options.origin
    )
    .unwrap();
    writeln!(out, "//!").unwrap();
    writeln!(
        out,
        "//! Seed {}, {} generations, {} active steps. Train: {}.",
        detector.seed,
        detector.generations,
        program.len(),
        scores(&detector.train)
    )
    .unwrap();
    if let Some(test) = &detector.test {
        writeln!(out, "//! Test: {}.", scores(test)).unwrap();
    }
    writeln!(out, "//!").unwrap();
    writeln!(
        out,
        "//! Generated code that needs only the `opencv` crate; it computes the same masks as the"
    )
    .unwrap();
    writeln!(
        out,
        "//! evolver's interpreter, bit for bit. Change the detector, not this file."
    )
    .unwrap();
    writeln!(out).unwrap();
    out
}

/// The module's source text.
pub fn export_rust(detector: &EvolvedDetector, options: &ExportOptions) -> String {
    let program = Program::compile(&detector.genome);
    let helpers = helpers_source(&program);

    let mut out = header(detector, &program, options);
    writeln!(out, "#![allow(dead_code, clippy::all)]").unwrap();
    writeln!(out).unwrap();
    out.push_str(&helpers);
    writeln!(out).unwrap();
    writeln!(
        out,
        "/// The object's mask (255 on the object, 0 elsewhere) in a BGR 8-bit image."
    )
    .unwrap();
    writeln!(
        out,
        "pub fn {}(bgr: &opencv::core::Mat) -> opencv::Result<opencv::core::Mat> {{",
        options.function_name
    )
    .unwrap();
    let names: Vec<String> = (0..INPUT_NAMES.len()).map(input_var).collect();
    writeln!(out, "    // The inputs: {}.", INPUT_NAMES.join(", ")).unwrap();
    writeln!(
        out,
        "    let [{}]: [opencv::core::Mat; {}] = input_channels(bgr)?",
        names.join(", "),
        names.len()
    )
    .unwrap();
    writeln!(out, "        .try_into()").unwrap();
    writeln!(
        out,
        "        .expect(\"input_channels gives {} planes\");",
        names.len()
    )
    .unwrap();
    let var = |s: Source| match s {
        Source::Input(c) => input_var(c),
        Source::Node(j) => step_var(j, detector.genome.nodes[j].function),
    };
    for step in &program.steps {
        let f = step.function;
        let p = &step.params;
        let sources: Vec<String> = step.sources[..f.arity()].iter().map(|&s| var(s)).collect();
        writeln!(
            out,
            "    // node {}: {}({}){} — {}",
            step.node,
            f.name(),
            sources.join(", "),
            param_comment(f, p),
            f.doc()
        )
        .unwrap();
        let name = step_var(step.node, f);
        writeln!(out, "    let mut {name} = opencv::core::Mat::default();").unwrap();
        let b = sources.get(1).unwrap_or(&sources[0]);
        writeln!(
            out,
            "    {}(&{}, &{}, &mut {name}, &Params {{ real: {:?}, i0: {}, i1: {}, freq: {:?}, orient: {:?} }})?;",
            helper_name(f),
            sources[0],
            b,
            p.real,
            p.i0,
            p.i1,
            p.freq,
            p.orient
        )
        .unwrap();
    }
    writeln!(
        out,
        "    // The mask: the output image where it exceeds 127."
    )
    .unwrap();
    writeln!(out, "    output_mask(&{})", var(program.output)).unwrap();
    writeln!(out, "}}").unwrap();
    out
}
