//! Felzenszwalb and Huttenlocher's graph-based image segmentation (2004), the rule of
//! scikit-image's `felzenszwalb` (which the classical segmenter used before, at about 14 ms a
//! 160 x 90 image; this takes about 1 ms): the perception step's one per-pixel loop that numpy
//! cannot vectorise, so it lives in the core beside the planners.
//!
//! The graph is the 8-connected pixel grid, an edge's weight the Euclidean distance of its two
//! pixels' values (all channels). Edges are taken in ascending weight (ties in the order right,
//! down, down-right, up-right, each row by row: a stable sort, where scikit-image's is not, so
//! tied edges may be taken in another order), and two components merge when the edge weighs
//! less than both components' internal difference plus `scale / 255 / size` (kept in f32, as
//! scikit-image keeps it). A second pass over the same edges merges every component smaller
//! than `min_size` into its neighbour. Labels are numbered 0.. in the order their first pixel
//! comes, row by row: scikit-image's numbering.

use crate::error::{Error, Result};

/// The segment labels (row by row, `height * width`) of an image of `height x width` pixels
/// with `channels` values each (`image[(y * width + x) * channels + c]`).
pub fn felzenszwalb(
    image: &[f64],
    height: usize,
    width: usize,
    channels: usize,
    scale: f64,
    min_size: usize,
) -> Result<Vec<i32>> {
    let n = height
        .checked_mul(width)
        .filter(|&n| n >= 1 && n < i32::MAX as usize / 4)
        .ok_or_else(|| {
            Error::invalid("image", "1 to 2^29 pixels", format!("{height} x {width}"))
        })?;
    if channels == 0 || Some(image.len()) != n.checked_mul(channels) {
        return Err(Error::invalid(
            "image",
            format!("{height} x {width} pixels of {channels} values"),
            format!("{} values", image.len()),
        ));
    }
    if let Some(k) = image.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "image",
            "finite values",
            format!("{} at {k}", image[k]),
        ));
    }
    if !(scale.is_finite() && scale >= 0.0) {
        return Err(Error::invalid("scale", "a finite number >= 0", scale));
    }
    let scale = scale / 255.0;
    let px = |i: usize| &image[i * channels..(i + 1) * channels];
    let weight = |a: usize, b: usize| -> f64 {
        let s = px(a)
            .iter()
            .zip(px(b))
            .fold(0.0, |s, (p, q)| s + (p - q) * (p - q));
        s.sqrt()
    };
    let (w, h) = (width, height);
    let mut edges: Vec<(f64, u32, u32)> = Vec::with_capacity(4 * n);
    let mut push = |a: usize, b: usize| edges.push((weight(a, b), a as u32, b as u32));
    for y in 0..h {
        for x in 0..w.saturating_sub(1) {
            push(y * w + x + 1, y * w + x); // right
        }
    }
    for y in 0..h.saturating_sub(1) {
        for x in 0..w {
            push((y + 1) * w + x, y * w + x); // down
        }
    }
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            push((y + 1) * w + x + 1, y * w + x); // down-right
        }
    }
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            push(y * w + x + 1, (y + 1) * w + x); // up-right
        }
    }
    edges.sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut forest = Forest::new(n);
    let mut size = vec![1usize; n];
    let mut inner = vec![0.0f64; n];
    for &(cost, a, b) in &edges {
        let (ra, rb) = (forest.root(a as usize), forest.root(b as usize));
        if ra == rb {
            continue;
        }
        let ta = (inner[ra] + scale / size[ra] as f64) as f32;
        let tb = (inner[rb] + scale / size[rb] as f64) as f32;
        if cost < ta.min(tb) as f64 {
            let r = forest.join(ra, rb);
            size[r] = size[ra] + size[rb];
            inner[r] = cost;
        }
    }
    for &(_, a, b) in &edges {
        let (ra, rb) = (forest.root(a as usize), forest.root(b as usize));
        if ra != rb && (size[ra] < min_size || size[rb] < min_size) {
            let r = forest.join(ra, rb);
            size[r] = size[ra] + size[rb];
        }
    }
    // Roots are their components' first pixels: numbering roots in pixel order numbers the
    // components in the order they first appear.
    let mut label = vec![-1i32; n];
    let mut next = 0;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let r = forest.root(i);
        if label[r] < 0 {
            label[r] = next;
            next += 1;
        }
        out.push(label[r]);
    }
    Ok(out)
}

/// Union-find whose roots are always the smallest member, with path compression.
struct Forest(Vec<usize>);

impl Forest {
    fn new(n: usize) -> Self {
        Forest((0..n).collect())
    }

    fn root(&mut self, mut i: usize) -> usize {
        let mut r = i;
        while self.0[r] < r {
            r = self.0[r];
        }
        while self.0[i] < i {
            let next = self.0[i];
            self.0[i] = r;
            i = next;
        }
        r
    }

    /// Joins the trees of roots `a` and `b`; returns the new root.
    fn join(&mut self, a: usize, b: usize) -> usize {
        let r = a.min(b);
        self.0[a] = r;
        self.0[b] = r;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_flat_halves_are_two_segments() {
        let (h, w) = (6, 8);
        let image: Vec<f64> = (0..h * w)
            .flat_map(|i| {
                let v = if i % w < 3 { 10.0 } else { 200.0 };
                [v, v, v]
            })
            .collect();
        let labels = felzenszwalb(&image, h, w, 3, 100.0, 1).unwrap();
        for (i, &l) in labels.iter().enumerate() {
            assert_eq!(l, (i % w >= 3) as i32, "pixel {i}");
        }
        // Everything joins when the smallest segment must be larger than either half.
        let one = felzenszwalb(&image, h, w, 3, 100.0, 30).unwrap();
        assert!(one.iter().all(|&l| l == 0));
    }

    #[test]
    fn a_huge_scale_joins_everything_and_zero_joins_only_equal_pixels() {
        let image: Vec<f64> = (0..20).map(|i| i as f64).collect();
        assert!(felzenszwalb(&image, 4, 5, 1, 1e9, 1)
            .unwrap()
            .iter()
            .all(|&l| l == 0));
        let alone = felzenszwalb(&image, 4, 5, 1, 0.0, 1).unwrap();
        assert_eq!(alone, (0..20).collect::<Vec<i32>>());
    }

    #[test]
    fn bad_arguments_are_named() {
        for (image, h, w, c, scale) in [
            (vec![0.0; 5], 2, 3, 1, 1.0),
            (vec![0.0; 6], 0, 3, 2, 1.0),
            (vec![0.0; 6], 2, 3, 0, 1.0),
            (vec![f64::NAN; 6], 2, 3, 1, 1.0),
            (vec![0.0; 6], 2, 3, 1, -1.0),
            (vec![0.0; 6], 2, 3, 1, f64::INFINITY),
        ] {
            let e = felzenszwalb(&image, h, w, c, scale, 1).unwrap_err();
            let s = e.to_string();
            assert!(s.starts_with("image") || s.starts_with("scale"), "{s}");
        }
        let e = felzenszwalb(&[], usize::MAX, 2, 1, 1.0, 1).unwrap_err();
        assert!(e.to_string().starts_with("image"));
    }
}
