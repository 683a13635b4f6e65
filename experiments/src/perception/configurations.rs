//! What the arm's configuration tells of where a thing is: the configurations met so far as
//! words of a `Vocabulary`, and the mutual information between a thing's cell and the word,
//! with what a sample of its size gives by chance. Apart from the self-model that uses it
//! (`self_identification`) because it is plain counting, tested on sequences with known
//! answers.

use std::collections::BTreeMap;

/// The arm's configurations met so far: each word a vector of joint angles.
#[derive(Clone, Debug, Default)]
pub struct Vocabulary {
    pub words: Vec<Vec<f64>>,
}

impl Vocabulary {
    /// The word of `joints`: the nearest existing one, or a new one when that is farther than
    /// `distance`.
    pub fn word(&mut self, joints: &[f64], distance: f64) -> usize {
        let nearest = self
            .words
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let d = w
                    .iter()
                    .zip(joints)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                (i, d)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match nearest {
            Some((i, d)) if d <= distance => i,
            _ => {
                self.words.push(joints.to_vec());
                self.words.len() - 1
            }
        }
    }
}

/// The information an entity's position carries about the arm's configuration, in bits.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Information {
    /// H(L), the entropy of the entity's cell.
    pub entropy: f64,
    /// MI(L; A) = H(L) − H(L|A).
    pub mutual: f64,
    /// What a sample this small adds by chance, in bits: to H(L), Miller–Madow's (m − 1)/2N
    /// nats for m occupied cells; to MI, its expectation when cell and word are independent,
    /// (m − 1)(k − 1)/2N nats for k words met (2N·MI is then χ² with that many degrees of
    /// freedom). With 10 cells and 17 words, 100 frames of a thing the arm does not move
    /// show about 1.0 bit of MI by chance.
    pub entropy_bias: f64,
    pub mutual_bias: f64,
}

impl Information {
    /// MI/H(L): 1 when the configuration fixes the cell, 0 when it says nothing of it; 0 for
    /// an entity that was only ever in one cell (nothing to explain).
    pub fn share(&self) -> f64 {
        if self.entropy > 1e-12 {
            self.mutual / self.entropy
        } else {
            0.0
        }
    }

    /// [`Information::share`] with what the sample's size gives by chance taken out.
    pub fn corrected_share(&self) -> f64 {
        if self.entropy > 1e-12 {
            (self.mutual - self.mutual_bias).max(0.0) / (self.entropy + self.entropy_bias)
        } else {
            0.0
        }
    }
}

/// MI between cell and configuration word over `pairs` of (cell, word), each one frame.
pub fn mutual_information(pairs: &[(usize, usize)]) -> Information {
    let n = pairs.len() as f64;
    if pairs.is_empty() {
        return Information::default();
    }
    let entropy_of = |counts: &mut dyn Iterator<Item = usize>, total: f64| -> f64 {
        counts
            .map(|c| {
                let p = c as f64 / total;
                -p * p.log2()
            })
            .sum()
    };
    let mut cells: BTreeMap<usize, usize> = BTreeMap::new();
    let mut by_word: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
    for &(cell, word) in pairs {
        *cells.entry(cell).or_default() += 1;
        *by_word.entry(word).or_default().entry(cell).or_default() += 1;
    }
    let entropy = entropy_of(&mut cells.values().copied(), n);
    let conditional: f64 = by_word
        .values()
        .map(|cells| {
            let m: usize = cells.values().sum();
            m as f64 / n * entropy_of(&mut cells.values().copied(), m as f64)
        })
        .sum();
    let per_bin = 1.0 / (2.0 * n * std::f64::consts::LN_2);
    Information {
        entropy,
        mutual: (entropy - conditional).max(0.0),
        entropy_bias: (cells.len() as f64 - 1.0) * per_bin,
        mutual_bias: (cells.len() as f64 - 1.0) * (by_word.len() as f64 - 1.0) * per_bin,
    }
}
