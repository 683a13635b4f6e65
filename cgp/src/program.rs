//! A genome's active graph, compiled into the steps that actually compute pixels.
//!
//! Compiling resolves the input pointer: the pointer functions are walked over the active nodes
//! in order, so each one becomes a plain reference to an input channel. What remains are pixel
//! steps whose identity (function, parameters, resolved sources) says exactly what they compute.
//! That identity is what lets an offspring reuse its parent's images: a step equal to the parent's
//! step at the same node, whose sources are inputs or reused steps, has the parent's image.

use crate::functions::{output_mask, Function, Kind, Params, INPUTS};
use crate::genome::Genome;
use crate::metrics::Confusion;
use crate::plane::Plane;
use crate::sample::Sample;
use opencv::core::Mat;
use rayon::prelude::*;
use std::sync::Arc;

/// Where a step's image comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Source {
    /// An input channel (0..INPUTS).
    Input(usize),
    /// The image of the step computed for this node.
    Node(usize),
}

/// One pixel operation of a compiled program.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The genome node it comes from.
    pub node: usize,
    pub function: Function,
    pub params: Params,
    /// The images it reads; the second is used only by functions of arity 2.
    pub sources: [Source; 2],
}

impl Step {
    fn used_sources(&self) -> &[Source] {
        &self.sources[..self.function.arity()]
    }
}

/// A genome's active graph in evaluation order.
#[derive(Clone, Debug, PartialEq)]
pub struct Program {
    pub steps: Vec<Step>,
    /// The image that is thresholded into the mask.
    pub output: Source,
    /// For each genome node, the index of its step (pixel nodes that are active only).
    step_of_node: Vec<Option<usize>>,
}

/// One node's images per genome node (`None` where the node is not computed).
pub type NodeImages = Vec<Option<Arc<Plane>>>;

impl Program {
    /// Compiles the active nodes of `genome`. The input pointer starts at channel 0.
    pub fn compile(genome: &Genome) -> Program {
        let active = genome.active();
        let mut resolved: Vec<Option<Source>> = vec![None; genome.nodes.len()];
        let mut step_of_node = vec![None; genome.nodes.len()];
        let mut steps = Vec::new();
        let mut pointer: i64 = 0;
        let source_of = |address: usize, resolved: &[Option<Source>]| -> Source {
            if address < INPUTS {
                Source::Input(address)
            } else {
                resolved[address - INPUTS].expect("an active node's sources are active and earlier")
            }
        };
        for (i, node) in genome.nodes.iter().enumerate() {
            if !active[i] {
                continue;
            }
            let params = node.params();
            match node.function.kind(&params) {
                Kind::Pointer { before, after } => {
                    pointer = (pointer + before as i64).rem_euclid(INPUTS as i64);
                    resolved[i] = Some(Source::Input(pointer as usize));
                    pointer = (pointer + after as i64).rem_euclid(INPUTS as i64);
                }
                Kind::Pixel => {
                    let a = source_of(node.inputs[0], &resolved);
                    let b = if node.function.arity() >= 2 {
                        source_of(node.inputs[1], &resolved)
                    } else {
                        a
                    };
                    step_of_node[i] = Some(steps.len());
                    steps.push(Step {
                        node: i,
                        function: node.function,
                        params,
                        sources: [a, b],
                    });
                    resolved[i] = Some(Source::Node(i));
                }
            }
        }
        let output = resolved
            .last()
            .copied()
            .flatten()
            .expect("the last node is always active");
        Program {
            steps,
            output,
            step_of_node,
        }
    }

    /// For each step, whether its image equals the one `parent` computes for the same node.
    pub fn reuse_from(&self, parent: &Program) -> Vec<bool> {
        let mut same_node = vec![false; self.step_of_node.len()];
        let mut reuse = Vec::with_capacity(self.steps.len());
        for step in &self.steps {
            let parent_step = parent
                .step_of_node
                .get(step.node)
                .copied()
                .flatten()
                .map(|k| &parent.steps[k]);
            let same = parent_step.is_some_and(|ps| {
                ps.function == step.function
                    && ps.params == step.params
                    && ps.used_sources() == step.used_sources()
            }) && step.used_sources().iter().all(|s| match *s {
                Source::Input(_) => true,
                Source::Node(j) => same_node[j],
            });
            same_node[step.node] = same;
            reuse.push(same);
        }
        reuse
    }

    /// Whether this program computes exactly what `parent` does (same steps, same output).
    pub fn same_as(&self, parent: &Program, reuse: &[bool]) -> bool {
        self.output == parent.output
            && match self.output {
                Source::Input(_) => true,
                Source::Node(i) => self.step_of_node[i].is_some_and(|k| reuse[k]),
            }
    }

    /// Number of pixel steps (the active nodes that compute something).
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Runs the program on one image's input channels. Steps marked in `reuse` take their image
    /// from `parent_images` instead of being computed. Returns every node's image.
    pub fn run(&self, inputs: &[Plane], reuse: Option<(&[bool], &NodeImages)>) -> NodeImages {
        let mut images: NodeImages = vec![None; self.step_of_node.len()];
        for (k, step) in self.steps.iter().enumerate() {
            if let Some((reuse, parent_images)) = reuse {
                if reuse[k] {
                    images[step.node] = parent_images[step.node].clone();
                    continue;
                }
            }
            let image = {
                let fetch = |s: Source| -> &Mat {
                    match s {
                        Source::Input(c) => inputs[c].mat(),
                        Source::Node(j) => images[j].as_ref().expect("sources run first").mat(),
                    }
                };
                let mut out = Mat::default();
                step.function.apply(
                    fetch(step.sources[0]),
                    fetch(step.sources[1]),
                    &mut out,
                    &step.params,
                );
                out
            };
            images[step.node] = Some(Arc::new(Plane::new(image)));
        }
        images
    }

    /// The image the output node holds after [`Program::run`].
    pub fn output_image<'a>(&self, inputs: &'a [Plane], images: &'a NodeImages) -> &'a Mat {
        match self.output {
            Source::Input(c) => inputs[c].mat(),
            Source::Node(j) => images[j].as_ref().expect("output was computed").mat(),
        }
    }

    /// The binary mask (0 or 255) of one image's input channels.
    pub fn mask(&self, inputs: &[Plane]) -> Mat {
        let images = self.run(inputs, None);
        output_mask(self.output_image(inputs, &images))
            .expect("thresholding an 8-bit image is total")
    }
}

/// Confusion count of a genome over a set of samples (for reporting train and test scores).
pub fn evaluate(genome: &Genome, samples: &[Sample]) -> Confusion {
    let program = Program::compile(genome);
    samples
        .par_iter()
        .map(|s| {
            let images = program.run(&s.inputs, None);
            s.confusion(program.output_image(&s.inputs, &images))
        })
        .sum()
}
