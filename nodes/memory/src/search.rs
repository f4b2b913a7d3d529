//! Stage one of experience retrieval: weighted squared distance over
//! `[ego | goal | history]` on a contiguous key matrix, top-K with scores.
//!
//! distance(q, x) = λ_e·Σ(q_e − x_e)²/s_e² + λ_g·Σ(q_g − x_g)²/s_g² + λ_h·Σ(q_h − x_h)²/s_h²,
//! with s = 1 (the paper and the reference code) or, with `standardize`, the standard
//! deviation of each column over the store. Score = exp(−distance) as in the reference.
//! Ties keep store order (lower row first), like the reference's stable sort.

use crate::record::{ExperienceKey, RecordError, EGO_DIM, GOAL_DIM};

/// Group weights λ_e, λ_g, λ_h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchWeights {
    /// Weight of the ego-state block.
    pub ego: f64,
    /// Weight of the mission-goal block.
    pub goal: f64,
    /// Weight of the history block.
    pub history: f64,
}

impl Default for SearchWeights {
    /// The paper's and reference code's `key_coefs = [1, 10, 1]`.
    fn default() -> Self {
        Self {
            ego: 1.0,
            goal: 10.0,
            history: 1.0,
        }
    }
}

/// How stage one ranks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SearchConfig {
    /// Group weights.
    pub weights: SearchWeights,
    /// Divide each column's squared difference by the column's variance over the store.
    pub standardize: bool,
}

/// One stage-one result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Row in the key matrix (load order).
    pub row: usize,
    /// The record's store id.
    pub id: i64,
    /// Weighted squared distance to the query.
    pub distance: f64,
    /// exp(−distance).
    pub score: f64,
}

// Columns are processed eight at a time into eight accumulators: floating-point sums are
// not reassociated by the compiler, so independent lanes are what lets it use SIMD.
const LANES: usize = 8;

/// The keys of every stored experience as one row-major `f32` matrix (rows padded to a
/// multiple of 8 with zeros), plus running column sums for standardisation.
///
/// `f32` because the scan is memory-bound: half the bytes is about half the time, and
/// seven significant digits are far finer than the keys' sensor precision. Distances that
/// differ only beyond that precision rank as ties (store order).
#[derive(Debug, Clone)]
pub struct KeyIndex {
    history_dim: usize,
    stride: usize,
    data: Vec<[f32; LANES]>,
    ids: Vec<i64>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
}

impl KeyIndex {
    /// An empty index for keys with `history_dim` history values.
    pub fn new(history_dim: usize) -> Self {
        let dim = EGO_DIM + GOAL_DIM + history_dim;
        let stride = dim.div_ceil(LANES) * LANES;
        Self {
            history_dim,
            stride,
            data: Vec::new(),
            ids: Vec::new(),
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
        }
    }

    /// Reserves room for `n` more rows.
    pub fn reserve(&mut self, n: usize) {
        self.data.reserve(n * self.stride / LANES);
        self.ids.reserve(n);
    }

    /// History values per key.
    pub fn history_dim(&self) -> usize {
        self.history_dim
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The store id of row `row`.
    pub fn id(&self, row: usize) -> i64 {
        self.ids[row]
    }

    fn dim(&self) -> usize {
        self.sum.len()
    }

    fn write_row(&self, key: &ExperienceKey, out: &mut Vec<f32>) {
        let values = key.ego.iter().chain(&key.goal).chain(&key.history);
        out.extend(values.map(|&v| v as f32));
        out.resize(out.len() + self.stride - self.dim(), 0.0);
    }

    /// Appends a validated key.
    pub fn push(&mut self, id: i64, key: &ExperienceKey) -> Result<(), RecordError> {
        key.validate(self.history_dim)?;
        let mut row = Vec::with_capacity(self.stride);
        self.write_row(key, &mut row);
        for (j, &v) in row[..self.dim()].iter().enumerate() {
            let v = f64::from(v);
            self.sum[j] += v;
            self.sum_sq[j] += v * v;
        }
        self.data.extend(blocks(&row));
        self.ids.push(id);
        Ok(())
    }

    /// Per-column weights (padded): group weight, divided by the column variance when
    /// standardising. A (near-)constant column keeps its raw scale, since dividing by
    /// ~0 would let rounding noise dominate.
    pub fn column_weights(&self, cfg: &SearchConfig) -> Vec<f64> {
        let mut w = vec![0.0; self.stride];
        let n = self.len() as f64;
        for (j, wj) in w.iter_mut().enumerate().take(self.dim()) {
            let group = if j < EGO_DIM {
                cfg.weights.ego
            } else if j < EGO_DIM + GOAL_DIM {
                cfg.weights.goal
            } else {
                cfg.weights.history
            };
            let mut scale = 1.0;
            if cfg.standardize && n >= 2.0 {
                let mean = self.sum[j] / n;
                let var = (self.sum_sq[j] / n - mean * mean).max(0.0);
                if var > 1e-12 {
                    scale = 1.0 / var;
                }
            }
            *wj = group * scale;
        }
        w
    }

    /// The `k` nearest rows to `query`, nearest first. `k` larger than the store returns
    /// every row; an empty store returns nothing.
    ///
    /// ```
    /// use agent_driver_memory::{ExperienceKey, KeyIndex, SearchConfig};
    /// let key = |v: f64| ExperienceKey { ego: vec![v; 9], goal: vec![0.0, 0.0, 1.0], history: vec![0.0; 10] };
    /// let mut index = KeyIndex::new(10);
    /// index.push(7, &key(0.0)).unwrap();
    /// index.push(8, &key(1.0)).unwrap();
    /// let hits = index.top_k(&key(0.9), 1, &SearchConfig::default()).unwrap();
    /// assert_eq!(hits[0].id, 8);
    /// ```
    pub fn top_k(
        &self,
        query: &ExperienceKey,
        k: usize,
        cfg: &SearchConfig,
    ) -> Result<Vec<Hit>, RecordError> {
        query.validate(self.history_dim)?;
        let weights: Vec<f32> = self
            .column_weights(cfg)
            .into_iter()
            .map(|w| w as f32)
            .collect();
        let mut q = Vec::with_capacity(self.stride);
        self.write_row(query, &mut q);
        Ok(self.top_k_prepared(&q, &weights, k))
    }

    fn top_k_prepared(&self, q: &[f32], w: &[f32], k: usize) -> Vec<Hit> {
        let k = k.min(self.len());
        if k == 0 {
            return Vec::new();
        }
        // A fixed row length (the common history sizes) lets the compiler unroll and
        // vectorise the row completely.
        let (qb, wb) = (blocks(q), blocks(w));
        let best = scan_rows(&self.data, &qb, &wb, k);
        best.into_iter()
            .map(|(distance, row)| {
                let distance = f64::from(distance);
                Hit {
                    row,
                    id: self.ids[row],
                    distance,
                    score: (-distance).exp(),
                }
            })
            .collect()
    }
}

/// The best `k` (distance, row) pairs of `data`, ascending, ties to the lower row: with
/// 256-bit vectors where the CPU has AVX2, else the baseline (SSE2) build of the same code.
fn scan_rows(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above), the only requirement of
        // scan_rows_avx2's target_feature.
        return unsafe { scan_rows_avx2(data, q, w, k) };
    }
    scan_rows_baseline(data, q, w, k)
}

/// [`scan_rows`] for any x86-64 (or other) CPU.
fn scan_rows_baseline(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    scan_by_width(data, q, w, k)
}

/// [`scan_rows`] compiled for AVX2. The same IEEE operations per lane in the same order:
/// Rust neither fuses multiply-adds nor reassociates sums, and AVX2 is enabled without
/// FMA, so wider vectors give bit-identical distances (tested against the baseline).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn scan_rows_avx2(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    scan_by_width(data, q, w, k)
}

/// A fixed row length (the common history sizes) lets the compiler unroll and vectorise
/// the row completely; inlined into each caller, so each gets its own vector width.
#[inline(always)]
fn scan_by_width(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    match q.len() {
        2 => scan::<2>(data, q, w, k),
        3 => scan::<3>(data, q, w, k),
        4 => scan::<4>(data, q, w, k),
        5 => scan::<5>(data, q, w, k),
        _ => scan_dyn(data, q, w, k),
    }
}

/// Splits a padded row into blocks of [`LANES`].
fn blocks(v: &[f32]) -> Vec<[f32; LANES]> {
    v.chunks_exact(LANES)
        .map(|c| c.try_into().expect("padded to LANES"))
        .collect()
}

/// Keeps the best `k` (distance, row) pairs, ascending; ties keep the lower row.
struct TopK {
    k: usize,
    best: Vec<(f32, usize)>,
    worst: f32,
}

impl TopK {
    fn new(k: usize) -> Self {
        Self {
            k,
            best: Vec::with_capacity(k + 1),
            worst: f32::INFINITY,
        }
    }

    #[inline(always)]
    fn offer(&mut self, d: f32, row: usize) {
        // Strictly less: an equal distance at a later row loses the tie.
        if self.best.len() < self.k || d < self.worst {
            let pos = self.best.partition_point(|&(bd, _)| bd <= d);
            self.best.insert(pos, (d, row));
            self.best.truncate(self.k);
            if self.best.len() == self.k {
                self.worst = self.best[self.k - 1].0;
            }
        }
    }
}

#[inline(always)]
fn lanes_sum(acc: [f32; LANES]) -> f32 {
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

#[inline(always)]
fn scan<const B: usize>(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    let q: &[[f32; LANES]; B] = q.try_into().expect("query has B blocks");
    let w: &[[f32; LANES]; B] = w.try_into().expect("weights have B blocks");
    let mut top = TopK::new(k);
    for (row, x) in data.chunks_exact(B).enumerate() {
        let x: &[[f32; LANES]; B] = x.try_into().expect("rows have B blocks");
        let mut acc = [0.0_f32; LANES];
        for b in 0..B {
            for l in 0..LANES {
                let diff = x[b][l] - q[b][l];
                acc[l] += w[b][l] * diff * diff;
            }
        }
        top.offer(lanes_sum(acc), row);
    }
    top.best
}

#[inline(always)]
fn scan_dyn(
    data: &[[f32; LANES]],
    q: &[[f32; LANES]],
    w: &[[f32; LANES]],
    k: usize,
) -> Vec<(f32, usize)> {
    let mut top = TopK::new(k);
    for (row, x) in data.chunks_exact(q.len()).enumerate() {
        let mut acc = [0.0_f32; LANES];
        for ((xc, qb), wb) in x.iter().zip(q).zip(w) {
            for l in 0..LANES {
                let diff = xc[l] - qb[l];
                acc[l] += wb[l] * diff * diff;
            }
        }
        top.offer(lanes_sum(acc), row);
    }
    top.best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(ego0: f64, goal: usize, hist0: f64) -> ExperienceKey {
        let mut ego = vec![0.0; 9];
        ego[0] = ego0;
        let mut g = vec![0.0; 3];
        g[goal] = 1.0;
        let mut history = vec![0.0; 10];
        history[0] = hist0;
        ExperienceKey {
            ego,
            goal: g,
            history,
        }
    }

    fn index(keys: &[ExperienceKey]) -> KeyIndex {
        let mut ix = KeyIndex::new(10);
        for (i, k) in keys.iter().enumerate() {
            ix.push(100 + i as i64, k).unwrap();
        }
        ix
    }

    const FWD: usize = 2;

    #[test]
    fn identical_query_has_distance_zero_and_score_one() {
        let ix = index(&[key(1.0, FWD, 0.0), key(2.0, FWD, 0.5), key(3.0, 0, 0.0)]);
        let hits = ix
            .top_k(&key(2.0, FWD, 0.5), 3, &SearchConfig::default())
            .unwrap();
        assert_eq!(hits[0].id, 101);
        assert_eq!(hits[0].distance, 0.0);
        assert_eq!(hits[0].score, 1.0);
        // row 0: ego diff 1, history diff 0.5 -> 1 + 0.25
        assert_eq!(hits[1].id, 100);
        assert_eq!(hits[1].distance, 1.25);
        assert_eq!(hits[1].score, (-1.25f64).exp());
        // row 2: ego diff 1, goal differs in two places (10 * 2), history 0.25 -> 21.25
        assert_eq!(hits[2].id, 102);
        assert_eq!(hits[2].distance, 21.25);
    }

    #[test]
    fn goal_weight_of_ten_dominates_a_small_ego_difference() {
        // A same-goal record 3 m/s off beats an identical-ego record with another goal:
        // 9 < 10 * 2.
        let ix = index(&[key(0.0, 0, 0.0), key(3.0, FWD, 0.0)]);
        let hits = ix
            .top_k(&key(0.0, FWD, 0.0), 1, &SearchConfig::default())
            .unwrap();
        assert_eq!(hits[0].id, 101);
        // With the goal weighted 1 the order flips (9 > 2).
        let cfg = SearchConfig {
            weights: SearchWeights {
                ego: 1.0,
                goal: 1.0,
                history: 1.0,
            },
            standardize: false,
        };
        assert_eq!(ix.top_k(&key(0.0, FWD, 0.0), 1, &cfg).unwrap()[0].id, 100);
    }

    #[test]
    fn ties_keep_store_order() {
        // Rows 1, 2, 3 are all at distance 1; only the first two of them fit in k = 3
        // after the exact match, in store order.
        let ix = index(&[
            key(5.0, FWD, 0.0),
            key(1.0, FWD, 0.0),
            key(-1.0, FWD, 0.0),
            key(0.0, FWD, 1.0),
            key(0.0, FWD, 0.0),
        ]);
        let hits = ix
            .top_k(&key(0.0, FWD, 0.0), 3, &SearchConfig::default())
            .unwrap();
        let ids: Vec<i64> = hits.iter().map(|h| h.id).collect();
        assert_eq!(ids, [104, 101, 102]);
        assert_eq!(hits[1].distance, hits[2].distance);
    }

    #[test]
    fn k_larger_than_store_returns_all_sorted() {
        let ix = index(&[key(3.0, FWD, 0.0), key(1.0, FWD, 0.0)]);
        let hits = ix
            .top_k(&key(0.0, FWD, 0.0), 10, &SearchConfig::default())
            .unwrap();
        let ids: Vec<i64> = hits.iter().map(|h| h.id).collect();
        assert_eq!(ids, [101, 100]);
    }

    #[test]
    fn empty_store_or_k_zero_returns_nothing() {
        let ix = KeyIndex::new(10);
        assert!(ix
            .top_k(&key(0.0, FWD, 0.0), 3, &SearchConfig::default())
            .unwrap()
            .is_empty());
        let ix = index(&[key(0.0, FWD, 0.0)]);
        assert!(ix
            .top_k(&key(0.0, FWD, 0.0), 0, &SearchConfig::default())
            .unwrap()
            .is_empty());
    }

    #[test]
    fn bad_query_is_an_error_not_a_panic() {
        let ix = index(&[key(0.0, FWD, 0.0)]);
        let mut q = key(0.0, FWD, 0.0);
        q.goal.pop();
        assert_eq!(
            ix.top_k(&q, 3, &SearchConfig::default())
                .unwrap_err()
                .to_string(),
            "mission_goal has 2 values, expected 3"
        );
    }

    #[test]
    fn standardisation_evens_out_column_scales() {
        // ego[0] spans ±100, history[0] spans ±0.1. Raw distance is decided by ego[0];
        // standardised, a history difference of one spread counts as much as an ego one.
        let ix = index(&[
            key(100.0, FWD, 0.0),
            key(-100.0, FWD, 0.0),
            key(0.0, FWD, 0.1),
            key(0.0, FWD, -0.1),
            key(10.0, FWD, 0.0), // row 4: ego off by 10, history exact
            key(0.0, FWD, 0.05), // row 5: ego exact, history off by 0.05
        ]);
        let q = key(0.0, FWD, 0.0);
        let raw = ix.top_k(&q, 1, &SearchConfig::default()).unwrap();
        assert_eq!(raw[0].id, 105);
        let std_cfg = SearchConfig {
            standardize: true,
            ..SearchConfig::default()
        };
        // Variances: ego[0] = (2·100² + 10²)/6 − (10/6)² ≈ 3347; history[0] ≈ 0.0038.
        // Row 4: 100/3347 ≈ 0.03; row 5: 0.0025/0.0038 ≈ 0.66.
        let hits = ix.top_k(&q, 2, &std_cfg).unwrap();
        assert_eq!(hits[0].id, 104);
        assert_eq!(hits[1].id, 105);
        // A constant column (ego[1..], all zero) keeps weight 1 rather than 1/0.
        let w = ix.column_weights(&std_cfg);
        assert_eq!(w[1], 1.0);
        // Every row has goal[2] = 1: constant too, so it keeps the raw group weight.
        assert_eq!(w[9 + 2], 10.0);
    }

    #[test]
    fn every_row_length_agrees_with_brute_force() {
        // History sizes that hit each unrolled width and the generic loop.
        for history_dim in [1, 6, 10, 14, 18, 30] {
            let mut ix = KeyIndex::new(history_dim);
            let mut seed = 0x9e37_79b9_u64;
            let mut next = || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (seed >> 33) as f64 / (1u64 << 31) as f64
            };
            let mut keys = Vec::new();
            for _ in 0..50 {
                let k = ExperienceKey {
                    ego: (0..9).map(|_| next()).collect(),
                    goal: (0..3).map(|_| next()).collect(),
                    history: (0..history_dim).map(|_| next()).collect(),
                };
                keys.push(k);
            }
            for (i, k) in keys.iter().enumerate() {
                ix.push(i as i64, k).unwrap();
            }
            let q = keys[7].clone();
            let brute = |k: &ExperienceKey| -> f64 {
                let sq = |a: &[f64], b: &[f64]| -> f64 {
                    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
                };
                sq(&k.ego, &q.ego) + 10.0 * sq(&k.goal, &q.goal) + sq(&k.history, &q.history)
            };
            let mut want: Vec<(f64, i64)> = keys
                .iter()
                .enumerate()
                .map(|(i, k)| (brute(k), i as i64))
                .collect();
            want.sort_by(|a, b| a.0.total_cmp(&b.0));
            let hits = ix.top_k(&q, 5, &SearchConfig::default()).unwrap();
            for (h, (d, id)) in hits.iter().zip(&want) {
                assert_eq!(h.id, *id, "history_dim {history_dim}");
                assert!(
                    (h.distance - d).abs() < 1e-5 * d.max(1.0),
                    "history_dim {history_dim}"
                );
            }
        }
    }

    #[test]
    fn avx2_scan_is_bit_identical_to_the_baseline_scan() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            let mut seed = 0x2545_f491_u64;
            let mut next = move || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                seed >> 11
            };
            // every unrolled width and the generic loop; coarse values (many ties) and
            // fine ones (rounding differences would show); raw and standardised weights
            for history_dim in [1, 6, 10, 14, 18, 30] {
                for coarse in [true, false] {
                    let mut ix = KeyIndex::new(history_dim);
                    let mut value = || {
                        let u = next();
                        if coarse {
                            (u % 3) as f64 * 0.5
                        } else {
                            (u as f64 / (1u64 << 53) as f64 - 0.5) * 37.0
                        }
                    };
                    let mut keys = Vec::new();
                    for i in 0..3_000 {
                        let k = ExperienceKey {
                            ego: (0..9).map(|_| value()).collect(),
                            goal: (0..3).map(|_| value()).collect(),
                            history: (0..history_dim).map(|_| value()).collect(),
                        };
                        ix.push(i, &k).unwrap();
                        keys.push(k);
                    }
                    for (qi, q) in keys.iter().step_by(97).enumerate() {
                        let cfg = SearchConfig {
                            standardize: qi % 2 == 1,
                            ..SearchConfig::default()
                        };
                        let w: Vec<f32> = ix
                            .column_weights(&cfg)
                            .into_iter()
                            .map(|w| w as f32)
                            .collect();
                        let mut qv = Vec::new();
                        ix.write_row(q, &mut qv);
                        let (qb, wb) = (blocks(&qv), blocks(&w));
                        let k = [1, 3, 10, 3_000][qi % 4];
                        let bits = |v: Vec<(f32, usize)>| {
                            v.into_iter()
                                .map(|(d, r)| (d.to_bits(), r))
                                .collect::<Vec<_>>()
                        };
                        // SAFETY: AVX2 is present (checked above)
                        let wide = unsafe { scan_rows_avx2(&ix.data, &qb, &wb, k) };
                        assert_eq!(
                            bits(wide),
                            bits(scan_rows_baseline(&ix.data, &qb, &wb, k)),
                            "history {history_dim} coarse {coarse} query {qi}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn padding_columns_have_zero_weight() {
        let ix = KeyIndex::new(10);
        let w = ix.column_weights(&SearchConfig::default());
        assert_eq!(w.len(), 24);
        assert_eq!(&w[22..], &[0.0, 0.0]);
        assert_eq!(
            KeyIndex::new(20)
                .column_weights(&SearchConfig::default())
                .len(),
            32
        );
        assert_eq!(w[8], 1.0);
        assert_eq!(w[9], 10.0);
        assert_eq!(w[12], 1.0);
    }
}
