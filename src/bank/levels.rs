//! The decision-tree variant of the bank: each VTI value is binned into discrete levels by a
//! [`LevelTable`] and a `linfa-trees` CART [`DecisionTree`] per VTI predicts the level of a chip
//! from its features ([`TreeModel`]). The predicted value is the mean training value of the
//! predicted level (the table's level centre when that level had no training chip).
//!
//! The default tables follow the two-stage physical-properties paper (Table 5: friction levels
//! `<0.1, 0.1–0.25, 0.25–0.5, 0.5–0.7, 0.7–0.8`, plus the paper's sixth, least slippery level
//! above 0.8), and analogous five-level tables for resistance and roughness over the simulator's
//! ranges (resistance 0.005..0.3, roughness 0.1..3 1/s), spaced roughly geometrically like the
//! paper's stiffness table (Table 6) because both quantities span more than a decade.

use linfa::traits::{Fit, Predict};
use linfa::DatasetBase;
use linfa_trees::DecisionTree;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

use super::{BankError, ChipLabels};

/// Bins of one VTI value: level `l` holds `edges[l-1] <= v < edges[l]`
/// (`edges` ascending; `labels.len() == centres.len() == edges.len() + 1`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelTable {
    pub name: String,
    pub edges: Vec<f64>,
    pub labels: Vec<String>,
    pub centres: Vec<f64>,
}

impl LevelTable {
    /// Number of levels (`edges.len() + 1`).
    pub fn n_levels(&self) -> usize {
        self.edges.len() + 1
    }

    /// The level of `v`: the number of edges at or below it.
    pub fn level_of(&self, v: f64) -> usize {
        self.edges.iter().filter(|&&e| v >= e).count()
    }

    /// Checks lengths, ordering and finiteness.
    pub fn validate(&self) -> Result<(), BankError> {
        let bad = |why: &str| BankError::LevelTable {
            name: self.name.clone(),
            why: why.to_string(),
        };
        if self.labels.len() != self.n_levels() || self.centres.len() != self.n_levels() {
            return Err(bad("labels and centres need edges.len() + 1 entries"));
        }
        if self
            .edges
            .iter()
            .chain(&self.centres)
            .any(|v| !v.is_finite())
        {
            return Err(bad("edges and centres must be finite"));
        }
        if self.edges.windows(2).any(|w| w[0] >= w[1]) {
            return Err(bad("edges must be strictly ascending"));
        }
        Ok(())
    }

    fn new(name: &str, edges: &[f64], labels: &[&str], centres: &[f64]) -> Self {
        Self {
            name: name.to_string(),
            edges: edges.to_vec(),
            labels: labels.iter().map(|s| s.to_string()).collect(),
            centres: centres.to_vec(),
        }
    }

    /// Friction μ: the two-stage paper's Table 5 plus its sixth level (> 0.8), up to the
    /// simulator's 1.2.
    pub fn default_friction() -> Self {
        Self::new(
            "friction",
            &[0.1, 0.25, 0.5, 0.7, 0.8],
            &[
                "very slippery",
                "slippery",
                "moderate",
                "grippy",
                "high grip",
                "very high grip",
            ],
            &[0.075, 0.175, 0.375, 0.6, 0.75, 1.0],
        )
    }

    /// Rolling resistance C_rr over 0.005..0.3 (asphalt ≈ 0.01, grass ≈ 0.05, sand 0.15–0.3).
    pub fn default_resistance() -> Self {
        Self::new(
            "resistance",
            &[0.015, 0.035, 0.08, 0.15],
            &["very low", "low", "medium", "high", "very high"],
            &[0.01, 0.025, 0.055, 0.115, 0.225],
        )
    }

    /// Roughness ρ (1/s) over 0.1..3.
    pub fn default_roughness() -> Self {
        Self::new(
            "roughness",
            &[0.3, 0.6, 1.2, 2.0],
            &["very smooth", "smooth", "medium", "rough", "very rough"],
            &[0.2, 0.45, 0.9, 1.6, 2.5],
        )
    }
}

/// One table per VTI value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelTables {
    pub resistance: LevelTable,
    pub roughness: LevelTable,
    pub friction: LevelTable,
}

impl Default for LevelTables {
    fn default() -> Self {
        Self {
            resistance: LevelTable::default_resistance(),
            roughness: LevelTable::default_roughness(),
            friction: LevelTable::default_friction(),
        }
    }
}

/// A predicted level and the value it stands for.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelPrediction {
    pub level: usize,
    pub value: f64,
}

/// Tree predictions for one chip; `None` where no training chip had that label.
pub type TreePrediction = crate::vti::Vti<Option<LevelPrediction>>;

/// The tree for one VTI value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VtiTree {
    table: LevelTable,
    tree: Option<DecisionTree<f32, usize>>,
    /// `(n_levels,)`: mean training value of each level, `None` if the level was empty.
    level_means: Vec<Option<f64>>,
    /// `(n_levels,)`: training chips per level.
    level_counts: Vec<u64>,
}

impl VtiTree {
    fn fit(
        features: ArrayView2<f32>,
        values: &[Option<f64>],
        table: &LevelTable,
        max_depth: usize,
    ) -> Result<Self, BankError> {
        table.validate()?;
        let nl = table.n_levels();
        let rows: Vec<usize> = (0..values.len())
            .filter(|&i| values[i].is_some_and(f64::is_finite))
            .collect();
        let mut sums = vec![0.0f64; nl];
        let mut level_counts = vec![0u64; nl];
        let mut targets = Vec::with_capacity(rows.len());
        for &i in &rows {
            let v = values[i].unwrap_or(0.0);
            let l = table.level_of(v);
            sums[l] += v;
            level_counts[l] += 1;
            targets.push(l);
        }
        let level_means = sums
            .iter()
            .zip(&level_counts)
            .map(|(&s, &n)| (n > 0).then(|| s / n as f64))
            .collect();
        let tree = if rows.is_empty() {
            None
        } else {
            let x: Array2<f32> = features.select(Axis(0), &rows);
            let ds = DatasetBase::new(x, Array1::from(targets));
            let tree = DecisionTree::params()
                .max_depth(Some(max_depth))
                .fit(&ds)
                .map_err(|e| BankError::Tree(e.to_string()))?;
            Some(canonicalise(
                tree,
                ds.records.view(),
                ds.targets.as_slice().unwrap_or(&[]),
                nl,
            )?)
        };
        Ok(Self {
            table: table.clone(),
            tree,
            level_means,
            level_counts,
        })
    }

    fn value_of(&self, level: usize) -> LevelPrediction {
        let value = self
            .level_means
            .get(level)
            .copied()
            .flatten()
            .or_else(|| self.table.centres.get(level).copied())
            .unwrap_or(f64::NAN);
        LevelPrediction { level, value }
    }

    /// Levels for every row of `x` (`(n_chips, n_features)`), or `None` without a tree.
    fn predict_levels(&self, x: ArrayView2<f32>) -> Option<Array1<usize>> {
        self.tree.as_ref().map(|t| t.predict(&x))
    }

    /// The level table.
    pub fn table(&self) -> &LevelTable {
        &self.table
    }

    /// Training chips per level, `(n_levels,)`.
    pub fn level_counts(&self) -> &[u64] {
        &self.level_counts
    }
}

/// linfa-trees picks the majority class of a node by iterating a `HashMap`, so ties (and the
/// unused predictions stored in inner nodes) vary from run to run. Recount every node over the
/// training rows that reach it and give ties to the lowest level, so that the same data always
/// gives the same tree and the same bytes in `bank.json`.
fn canonicalise(
    tree: DecisionTree<f32, usize>,
    x: ArrayView2<f32>,
    targets: &[usize],
    n_levels: usize,
) -> Result<DecisionTree<f32, usize>, BankError> {
    let err = |e: serde_json::Error| BankError::Tree(format!("canonicalising: {e}"));
    let mut v = serde_json::to_value(&tree).map_err(err)?;
    let rows: Vec<usize> = (0..x.nrows()).collect();
    if let Some(root) = v.get_mut("root_node") {
        fix_node(root, x, targets, &rows, n_levels, 0);
    }
    serde_json::from_value(v).map_err(err)
}

fn fix_node(
    node: &mut serde_json::Value,
    x: ArrayView2<f32>,
    targets: &[usize],
    rows: &[usize],
    n_levels: usize,
    depth: usize,
) {
    if rows.is_empty() || depth > 256 {
        return;
    }
    let mut counts = vec![0usize; n_levels];
    for &r in rows {
        if let Some(c) = targets.get(r).and_then(|&t| counts.get_mut(t)) {
            *c += 1;
        }
    }
    let modal = counts
        .iter()
        .enumerate()
        .fold(
            (0usize, 0usize),
            |a, (l, &c)| if c > a.1 { (l, c) } else { a },
        )
        .0;
    node["prediction"] = serde_json::Value::from(modal);
    if node["leaf_node"].as_bool().unwrap_or(true) {
        return;
    }
    let feature = node["feature_idx"].as_u64().unwrap_or(0) as usize;
    let split = node["split_value"].as_f64().unwrap_or(0.0) as f32;
    let (left, right): (Vec<usize>, Vec<usize>) = rows
        .iter()
        .partition(|&&r| x.get((r, feature)).is_some_and(|&v| v < split));
    if let Some(l) = node.get_mut("left_child") {
        fix_node(l, x, targets, &left, n_levels, depth + 1);
    }
    if let Some(r) = node.get_mut("right_child") {
        fix_node(r, x, targets, &right, n_levels, depth + 1);
    }
}

/// Per-VTI CART trees over the chip features.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TreeModel {
    n_features: usize,
    max_depth: usize,
    resistance: VtiTree,
    roughness: VtiTree,
    friction: VtiTree,
}

impl TreeModel {
    /// Default depth cap of the trees.
    pub const DEFAULT_MAX_DEPTH: usize = 8;

    /// Fits one tree per VTI on the chips that carry that label.
    ///
    /// * `features`: `(n_chips, n_features)`, normalised like the bank's.
    /// * `labels`: `(n_chips,)`.
    pub fn fit(
        features: ArrayView2<f32>,
        labels: &[ChipLabels],
        tables: &LevelTables,
        max_depth: usize,
    ) -> Result<Self, BankError> {
        if features.nrows() != labels.len() {
            return Err(BankError::TrainingSetShape {
                what: "labels",
                got: labels.len(),
                expected: features.nrows(),
            });
        }
        if let Some(row) =
            (0..features.nrows()).find(|&i| features.row(i).iter().any(|v| !v.is_finite()))
        {
            return Err(BankError::NonFinite { row });
        }
        let pick = |f: fn(&ChipLabels) -> Option<f64>| labels.iter().map(f).collect::<Vec<_>>();
        let max_depth = max_depth.max(1);
        Ok(Self {
            n_features: features.ncols(),
            max_depth,
            resistance: VtiTree::fit(
                features,
                &pick(|l| l.resistance),
                &tables.resistance,
                max_depth,
            )?,
            roughness: VtiTree::fit(
                features,
                &pick(|l| l.roughness),
                &tables.roughness,
                max_depth,
            )?,
            friction: VtiTree::fit(features, &pick(|l| l.friction), &tables.friction, max_depth)?,
        })
    }

    /// Number of features the trees expect.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The per-VTI trees (resistance, roughness, friction).
    pub fn trees(&self) -> [&VtiTree; 3] {
        [&self.resistance, &self.roughness, &self.friction]
    }

    /// Predictions for one chip `x` (`(n_features,)`).
    pub fn predict(&self, x: ArrayView1<f32>) -> TreePrediction {
        let x2 = x.insert_axis(Axis(0));
        let mut out = Vec::with_capacity(1);
        self.predict_batch(x2, &mut out);
        out.pop().unwrap_or_default()
    }

    /// Predictions for every row of `xs` (`(n_chips, n_features)`) into `out` (cleared first).
    pub fn predict_batch(&self, xs: ArrayView2<f32>, out: &mut Vec<TreePrediction>) {
        out.clear();
        out.resize(xs.nrows(), TreePrediction::default());
        if xs.ncols() != self.n_features {
            return;
        }
        let r = self.resistance.predict_levels(xs);
        let g = self.roughness.predict_levels(xs);
        let f = self.friction.predict_levels(xs);
        for (i, p) in out.iter_mut().enumerate() {
            p.resistance = r.as_ref().map(|l| self.resistance.value_of(l[i]));
            p.roughness = g.as_ref().map(|l| self.roughness.value_of(l[i]));
            p.friction = f.as_ref().map(|l| self.friction.value_of(l[i]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256Plus;

    #[test]
    fn default_tables_are_valid_and_bin_correctly() {
        let t = LevelTables::default();
        for table in [&t.resistance, &t.roughness, &t.friction] {
            table.validate().unwrap();
        }
        let f = &t.friction;
        assert_eq!(f.level_of(0.05), 0);
        assert_eq!(f.level_of(0.1), 1);
        assert_eq!(f.level_of(0.3), 2);
        assert_eq!(f.level_of(0.69), 3);
        assert_eq!(f.level_of(0.75), 4);
        assert_eq!(f.level_of(1.2), 5);
        let mut bad = t.friction.clone();
        bad.labels.pop();
        assert!(bad.validate().is_err());
    }

    #[test]
    fn recovers_levels_on_separable_data() {
        // Feature 0 decides the resistance level, feature 1 the friction level; no roughness.
        let mut rng = Xoshiro256Plus::seed_from_u64(11);
        let tables = LevelTables::default();
        let res_values = [0.01, 0.025, 0.055, 0.115, 0.225];
        let fr_values = [0.05, 0.2, 0.4, 0.6];
        let n = 400;
        let mut x = Array2::<f32>::zeros((n, 3));
        let mut labels = Vec::new();
        let mut truth = Vec::new();
        for i in 0..n {
            let a = i % 5;
            let b = (i / 5) % 4;
            x[[i, 0]] = a as f32 + rng.gen_range(-0.3..0.3);
            x[[i, 1]] = b as f32 * 2.0 + rng.gen_range(-0.5..0.5);
            x[[i, 2]] = rng.gen_range(-1.0..1.0);
            labels.push(ChipLabels {
                resistance: Some(res_values[a]),
                roughness: None,
                friction: Some(fr_values[b]),
            });
            truth.push((a, b));
        }
        let model = TreeModel::fit(x.view(), &labels, &tables, 6).unwrap();
        let mut preds = Vec::new();
        model.predict_batch(x.view(), &mut preds);
        for (p, &(a, b)) in preds.iter().zip(&truth) {
            let r = p.resistance.unwrap();
            assert_eq!(r.level, tables.resistance.level_of(res_values[a]));
            assert!((r.value - res_values[a]).abs() < 1e-12);
            let f = p.friction.unwrap();
            assert_eq!(f.level, tables.friction.level_of(fr_values[b]));
            assert!((f.value - fr_values[b]).abs() < 1e-12);
            assert!(p.roughness.is_none());
        }
        // single-chip path agrees, and the model survives a JSON round trip
        let json = serde_json::to_string(&model).unwrap();
        let back: TreeModel = serde_json::from_str(&json).unwrap();
        assert_eq!(back.predict(x.row(7)), preds[7]);
    }
}
