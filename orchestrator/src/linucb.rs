//! LinUCB's arithmetic (Li et al., 2010): one ridge regression of the reward on the actions'
//! contexts, and each candidate's estimate plus its exploration bonus. Its own file because it
//! is linear algebra with nothing of the robot in it; [`crate::strategy`] says what a context is.

/// The ridge penalty of LinUCB's regression (in reward² units): a prior that every weight is
/// near zero, which also keeps the design matrix invertible from the first step.
const RIDGE: f64 = 1.0;

/// LinUCB's score of each of `candidates`, from the contexts of the actions taken and the
/// rewards they brought.
pub fn lin_ucb(taken: &[(&[f64], f64)], candidates: &[Vec<f64>], exploration: f64) -> Vec<f64> {
    use nalgebra::{DMatrix, DVector};
    let d = candidates.first().map_or(0, |c| c.len());
    let mut a = DMatrix::<f64>::identity(d, d) * RIDGE;
    let mut b = DVector::<f64>::zeros(d);
    for (x, r) in taken.iter().filter(|(x, _)| x.len() == d) {
        let x = DVector::from_column_slice(x);
        a += &x * x.transpose();
        b += &x * *r;
    }
    let inverse = a
        .try_inverse()
        .expect("a ridge-regularised design matrix is invertible");
    let theta = &inverse * b;
    candidates
        .iter()
        .map(|c| {
            let x = DVector::from_column_slice(c);
            theta.dot(&x) + exploration * x.dot(&(&inverse * &x)).max(0.0).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::lin_ucb;

    #[test]
    fn the_scores_are_those_of_the_ridge_regression() {
        // The scores are those of the ridge regression: with no history every estimate is 0
        // and the bonus is the context's norm under the prior.
        let s = lin_ucb(
            &[],
            &[vec![1.0, 0.0, 0.0, 0.0], vec![2.0, 0.0, 0.0, 0.0]],
            0.5,
        );
        assert!(
            (s[0] - 0.5).abs() < 1e-12 && (s[1] - 1.0).abs() < 1e-12,
            "{s:?}"
        );
        // One observation x = (1) with reward r: theta = r / (1 + 1).
        let s = lin_ucb(&[(&[1.0], 0.4)], &[vec![1.0]], 0.0);
        assert!((s[0] - 0.2).abs() < 1e-12, "{s:?}");
    }
}
