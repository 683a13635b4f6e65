//! Genomes: fixed-length lists of nodes, their random creation, mutation and validation.
//!
//! Addresses: `0..INPUTS` are the input channels (R, G, B, H, S, V, grey), `INPUTS + i` is node
//! `i`. A node may read the inputs directly or any of the `levels_back` addresses before it, and
//! additionally the pointer functions (`inp`, `inpp`, `skip`) reach the inputs as in the original
//! CGP-IP. The last node is the output.

use crate::functions::{Function, Params, INPUTS};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// What a step of [`Genome::with_channel_program`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Read {
    /// The program's input channel.
    Channel,
    /// The image of an earlier step (by its index among the steps).
    Step(usize),
}

/// Integer genes lie in `0..INT_GENES`.
pub const INT_GENES: i32 = 16;

/// One node: a function, two connections and its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Node {
    pub function: Function,
    /// Addresses of the images it reads (only the first `arity` are used).
    pub inputs: [usize; 2],
    /// The real parameter, in -1..=1.
    pub real: f64,
    /// The integer parameters (kernel sizes, shifts, choices), in `0..INT_GENES`.
    pub ints: [i32; 2],
    /// Gabor frequency and orientation, in 0..=1.
    pub gabor: [f64; 2],
}

impl Node {
    /// The genes its function reads, as the function bodies see them (unread genes are 0).
    pub fn params(&self) -> Params {
        self.function.canonical(Params {
            real: self.real,
            i0: self.ints[0],
            i1: self.ints[1],
            freq: self.gabor[0],
            orient: self.gabor[1],
        })
    }
}

/// Which functions a genome's nodes may be. `Classic` is the CGP-IP set every run used before
/// there was a choice (and still the default, so that what was measured stays reproducible);
/// `Shape` adds the shape-aware functions (regions kept by area, circularity, aspect,
/// solidity, place; holes filled; distance transform; Hough circles and lines; watershed).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum FunctionSet {
    #[default]
    Classic,
    Shape,
}

impl FunctionSet {
    /// The set's functions, in a fixed order (a function gene draws an index into it); `Shape`'s
    /// list extends `Classic`'s.
    pub fn members(self) -> &'static [Function] {
        match self {
            FunctionSet::Classic => Function::CLASSIC,
            FunctionSet::Shape => Function::ALL,
        }
    }

    pub fn is_classic(&self) -> bool {
        *self == FunctionSet::Classic
    }
}

/// The shape every genome of a run shares: how many nodes, how far back they reach, and which
/// functions they may be.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shape {
    /// Number of nodes (the last is the output).
    pub nodes: usize,
    /// How far back a connection may reach, counted in addresses.
    pub levels_back: usize,
    /// The functions a node's function gene draws from (absent from the files of classic runs,
    /// which were written before there was a choice).
    #[serde(default, skip_serializing_if = "FunctionSet::is_classic")]
    pub functions: FunctionSet,
}

impl Default for Shape {
    fn default() -> Self {
        Shape {
            nodes: 50,
            levels_back: 50,
            functions: FunctionSet::Classic,
        }
    }
}

impl Shape {
    /// The addresses node `i` may connect to.
    fn connections(&self, i: usize) -> std::ops::Range<usize> {
        let hi = INPUTS + i;
        hi.saturating_sub(self.levels_back.max(1))..hi
    }
}

/// A CGP-IP program: nodes in order; the last one's image, thresholded, is the mask.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Genome {
    pub nodes: Vec<Node>,
}

/// A genome gene that is out of its range, named by node and field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("node {node}: field `{field}`: {problem}")]
pub struct GeneError {
    pub node: usize,
    pub field: &'static str,
    pub problem: String,
}

const GENES_PER_NODE: usize = 8;

impl Genome {
    /// A genome with every gene drawn uniformly.
    pub fn random(shape: Shape, rng: &mut impl Rng) -> Genome {
        let nodes = (0..shape.nodes.max(1))
            .map(|i| {
                let mut node = Node {
                    function: Function::Inp,
                    inputs: [0, 0],
                    real: 0.0,
                    ints: [0, 0],
                    gabor: [0.0, 0.0],
                };
                for gene in 0..GENES_PER_NODE {
                    mutate_gene(&mut node, gene, &shape, i, rng);
                }
                node
            })
            .collect();
        Genome { nodes }
    }

    /// A copy in which every gene is redrawn with probability `rate`.
    pub fn mutated(&self, shape: Shape, rate: f64, rng: &mut impl Rng) -> Genome {
        let mut child = self.clone();
        let rate = rate.clamp(0.0, 1.0);
        for (i, node) in child.nodes.iter_mut().enumerate() {
            for gene in 0..GENES_PER_NODE {
                if rng.random_bool(rate) {
                    mutate_gene(node, gene, &shape, i, rng);
                }
            }
        }
        child
    }

    /// A copy in which genes are redrawn one at a time, at random, until `accept` (shown the
    /// copy and the index of the node just changed) takes it. The inactive genes changed on
    /// the way drift neutrally. See `Mutation::SingleActive`, whose test compares compiled
    /// programs (which this module knows nothing of).
    pub fn mutated_until(
        &self,
        shape: Shape,
        rng: &mut impl Rng,
        mut accept: impl FnMut(&Genome, usize) -> bool,
    ) -> Genome {
        let mut child = self.clone();
        loop {
            let i = rng.random_range(0..child.nodes.len());
            let gene = rng.random_range(0..GENES_PER_NODE);
            mutate_gene(&mut child.nodes[i], gene, &shape, i, rng);
            if accept(&child, i) {
                return child;
            }
        }
    }

    /// A copy whose last nodes compute `steps` on input channel `channel`, and nothing else:
    /// a pointer function that reads the channel, then the steps in order, the last of them
    /// the output. A step reads the channel or an earlier step ([`Read`]); every other node is
    /// left as it was, inactive, as material for mutation. This is how a one-channel baseline
    /// (a band, Otsu) is written as a genome; the pointer reaches any channel whatever
    /// `levels_back` is. `None` when the genome is too short to hold them, or a step would
    /// read further back than `levels_back` allows (or `channel` is not an input).
    pub fn with_channel_program(
        &self,
        shape: Shape,
        channel: usize,
        steps: &[(Node, [Read; 2])],
    ) -> Option<Genome> {
        let n = self.nodes.len();
        if n < steps.len() + 1 || steps.is_empty() || channel >= INPUTS {
            return None;
        }
        let first = n - steps.len();
        let pointer = first - 1;
        let mut genome = self.clone();
        // The first active pointer starts at channel 0: `inp` reads it, `skip` by i0 reads
        // channel 1 + i0 (i0 < 6).
        let (function, i0) = match channel {
            0 => (Function::Inp, 0),
            c => (Function::Skip, c as i32 - 1),
        };
        // A pointer's connection genes are unread: any address within reach will do.
        let before = shape.connections(pointer).start;
        genome.nodes[pointer] = Node {
            function,
            inputs: [before, before],
            real: 0.0,
            ints: [i0, 0],
            gabor: [0.0, 0.0],
        };
        for (k, (node, reads)) in steps.iter().enumerate() {
            let i = first + k;
            let address = |r: Read| match r {
                Read::Channel => Some(INPUTS + pointer),
                Read::Step(j) => (j < k).then_some(INPUTS + first + j),
            };
            let inputs = [address(reads[0])?, address(reads[1])?];
            if inputs.iter().any(|a| !shape.connections(i).contains(a)) {
                return None;
            }
            genome.nodes[i] = Node {
                inputs,
                ..node.clone()
            };
        }
        Some(genome)
    }

    /// Which nodes the output depends on.
    pub fn active(&self) -> Vec<bool> {
        let mut active = vec![false; self.nodes.len()];
        if let Some(last) = active.last_mut() {
            *last = true;
        }
        for i in (0..self.nodes.len()).rev() {
            if !active[i] {
                continue;
            }
            let node = &self.nodes[i];
            for &address in &node.inputs[..node.function.arity()] {
                if address >= INPUTS {
                    active[address - INPUTS] = true;
                }
            }
        }
        active
    }

    /// Checks every gene against its range; a genome read from a file must pass before it runs.
    pub fn validate(&self) -> Result<(), GeneError> {
        if self.nodes.is_empty() {
            return Err(GeneError {
                node: 0,
                field: "nodes",
                problem: "a genome needs at least one node".into(),
            });
        }
        for (i, node) in self.nodes.iter().enumerate() {
            let err = |field, problem: String| GeneError {
                node: i,
                field,
                problem,
            };
            for (k, &address) in node.inputs.iter().enumerate() {
                if address >= INPUTS + i {
                    return Err(err(
                        if k == 0 { "inputs[0]" } else { "inputs[1]" },
                        format!(
                            "address {address} does not point back (node {i} may read addresses 0..{})",
                            INPUTS + i
                        ),
                    ));
                }
            }
            if !(node.real.is_finite() && (-1.0..=1.0).contains(&node.real)) {
                return Err(err("real", format!("{} is outside -1..=1", node.real)));
            }
            for (k, &v) in node.ints.iter().enumerate() {
                if !(0..INT_GENES).contains(&v) {
                    return Err(err(
                        if k == 0 { "ints[0]" } else { "ints[1]" },
                        format!("{v} is outside 0..{INT_GENES}"),
                    ));
                }
            }
            for (k, &v) in node.gabor.iter().enumerate() {
                if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                    return Err(err(
                        if k == 0 { "gabor[0]" } else { "gabor[1]" },
                        format!("{v} is outside 0..=1"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Redraws gene `gene` of node `i` of a genome of `shape`.
fn mutate_gene(node: &mut Node, gene: usize, shape: &Shape, i: usize, rng: &mut impl Rng) {
    match gene {
        0 => {
            let functions = shape.functions.members();
            node.function = functions[rng.random_range(0..functions.len())];
        }
        1 | 2 => node.inputs[gene - 1] = rng.random_range(shape.connections(i)),
        3 => node.real = rng.random_range(-1.0..=1.0),
        4 | 5 => node.ints[gene - 4] = rng.random_range(0..INT_GENES),
        _ => node.gabor[gene - 6] = rng.random_range(0.0..=1.0),
    }
}
