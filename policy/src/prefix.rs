//! Training-time real-time chunking (Black et al. 2025, its training-time variant): a network given the
//! leading rows of its chunk. On the wall clock the rows that play while the next chunk is computed are
//! already fixed (the running chunk's); a network given them predicts the rest to continue them, so the
//! switch to the new chunk does not jump.
//!
//! The given rows are data, not noise to remove (the paper's per-row "clean" time, for a UNet that has one
//! time input per chunk): they enter the network as they are, on every noise level, beside a mask channel
//! that says which rows they are, and every denoiser output and jump carries them unchanged. So the
//! probability-flow ODE does not move them and a training loss has no error on them.

use candle_core::{Result, Tensor};
use rand::rngs::StdRng;
use rand::Rng;

/// The given leading rows of a batch of chunks.
#[derive(Clone)]
pub struct Prefix {
    /// (B, T, D): the given rows, zero after each sample's prefix.
    rows: Tensor,
    /// (B, T, 1): 1 on a given row.
    mask: Tensor,
    /// (B, T, 1): 1 - mask.
    free: Tensor,
}

impl Prefix {
    /// Sample b's first `lengths[b]` rows of `chunks` (B, T, D) given.
    pub fn leading(chunks: &Tensor, lengths: &[usize]) -> Result<Self> {
        let (b, horizon, _) = chunks.dims3()?;
        if lengths.len() != b {
            candle_core::bail!("{} prefix lengths for {b} chunks", lengths.len());
        }
        if let Some(n) = lengths.iter().find(|&&n| n > horizon) {
            candle_core::bail!("a prefix of {n} rows in a chunk of {horizon}");
        }
        let mask: Vec<f32> = lengths
            .iter()
            .flat_map(|&n| (0..horizon).map(move |i| if i < n { 1.0 } else { 0.0 }))
            .collect();
        let mask =
            Tensor::from_vec(mask, (b, horizon, 1), chunks.device())?.to_dtype(chunks.dtype())?;
        let free = mask.affine(-1.0, 1.0)?;
        Ok(Self {
            rows: chunks.broadcast_mul(&mask)?,
            mask,
            free,
        })
    }

    /// No row given, for chunks shaped like `like`.
    pub fn empty(like: &Tensor) -> Result<Self> {
        Self::leading(&like.zeros_like()?, &vec![0; like.dim(0)?])
    }

    /// `x` with the given rows in place of its own.
    pub fn impose(&self, x: &Tensor) -> Result<Tensor> {
        x.broadcast_mul(&self.free)? + &self.rows
    }

    /// `x` with `prefix`'s rows in place of its own where there is one, `x` itself where not.
    pub fn impose_if(prefix: Option<&Prefix>, x: Tensor) -> Result<Tensor> {
        match prefix {
            Some(p) => p.impose(&x),
            None => Ok(x),
        }
    }

    /// The network's input: the preconditioned sample on the free rows, the given rows as they are, and the
    /// mask as one more channel, (B, T, D + 1).
    pub fn network_input(&self, scaled: &Tensor) -> Result<Tensor> {
        Tensor::cat(&[&self.impose(scaled)?, &self.mask], 2)
    }
}

/// Prefix lengths of a training batch of `b` chunks: uniform over 0..=max rows each (0 is the first chunk
/// of an episode, which continues nothing).
pub fn draw_lengths(rng: &mut StdRng, b: usize, max: usize) -> Vec<usize> {
    (0..b).map(|_| rng.random_range(0..=max)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn chunks() -> Tensor {
        let v: Vec<f32> = (0..2 * 4 * 3).map(|i| i as f32 + 1.0).collect();
        Tensor::from_vec(v, (2, 4, 3), &Device::Cpu).unwrap()
    }

    #[test]
    fn given_rows_replace_the_sample_and_the_mask_says_which() {
        let given = chunks();
        let prefix = Prefix::leading(&given, &[1, 3]).unwrap();
        let x = Tensor::full(-7f32, (2, 4, 3), &Device::Cpu).unwrap();
        let imposed = prefix.impose(&x).unwrap().to_vec3::<f32>().unwrap();
        let given = given.to_vec3::<f32>().unwrap();
        for (b, n) in [(0, 1), (1, 3)] {
            for i in 0..4 {
                let want = if i < n { &given[b][i] } else { &vec![-7.0; 3] };
                assert_eq!(&imposed[b][i], want, "sample {b} row {i}");
            }
        }
        let input = prefix.network_input(&x).unwrap();
        assert_eq!(input.dims(), &[2, 4, 4]);
        let mask: Vec<Vec<f32>> = input
            .narrow(2, 3, 1)
            .unwrap()
            .squeeze(2)
            .unwrap()
            .to_vec2()
            .unwrap();
        assert_eq!(mask, vec![vec![1., 0., 0., 0.], vec![1., 1., 1., 0.]]);
    }

    #[test]
    fn an_empty_prefix_changes_nothing_and_bad_lengths_are_refused() {
        let x = chunks();
        let empty = Prefix::empty(&x).unwrap();
        let same = empty.impose(&x).unwrap();
        assert_eq!(same.to_vec3::<f32>().unwrap(), x.to_vec3::<f32>().unwrap());
        assert!(Prefix::leading(&x, &[1]).is_err());
        assert!(Prefix::leading(&x, &[1, 5]).is_err());
    }

    #[test]
    fn training_lengths_cover_zero_to_max() {
        let mut rng = crate::rng::seeded(3);
        let lengths = draw_lengths(&mut rng, 2000, 5);
        for n in 0..=5 {
            let count = lengths.iter().filter(|&&l| l == n).count();
            assert!((250..420).contains(&count), "{n} rows drawn {count} times");
        }
        assert!(lengths.iter().all(|&l| l <= 5));
    }
}
