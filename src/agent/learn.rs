//! Learning from labelled chips: tag updates of known exemplars, candidates promoted to
//! exemplars, the cold start's first bank, and the refits that run in a background thread.

use crate::agent::{
    labels_of, sq_dist, Agent, ChipPayload, Labelled, RefitJob, ONLINE_FIRST_S, ONLINE_SPLIT_S,
};
use crate::bank::Learner;
use crate::bank::{
    BankError, BankMeta, BankParams, ChipSource, ExemplarBank, ProvenanceEntry, TrainingRow,
    TrainingSet,
};
use crate::labels::Resolved;
use crate::predict::FramePredictor;
use ndarray::ArrayView1;
use rand::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256Plus;

impl Agent {
    pub(super) fn enqueue(&mut self, resolved: Vec<Resolved<ChipPayload>>) {
        for r in resolved {
            if r.label.is_none() {
                continue;
            }
            self.stats.labels_received += 1;
            if self.queue.len() >= self.params.learn_queue {
                self.queue.pop_front();
                self.stats.dropped_labels += 1;
            }
            self.queue.push_back(r);
        }
    }

    /// Learns from at most `budget` queued chips, then refits if due. While a background
    /// refit runs, the queue waits (the refit would overwrite what is learnt meanwhile).
    pub(super) fn learn(&mut self, budget: usize) {
        self.poll_refit(false);
        if self.job.is_none() {
            for _ in 0..budget {
                let Some(r) = self.queue.pop_front() else {
                    break;
                };
                self.learn_one(r);
            }
        }
        self.maybe_refit();
    }

    pub(super) fn learn_one(&mut self, r: Resolved<ChipPayload>) {
        let Some(labels) = labels_of(&r) else { return };
        let source = ChipSource {
            log: self.params.log_name.clone(),
            stamp_ns: r.seen.stamp_ns,
            x: r.seen.chip.x,
            y: r.seen.chip.y,
        };
        let mut features = r.payload.features;
        if !r.payload.normalised {
            if let Some(norm) = &self.norm {
                let n = features.len();
                let ok = ndarray::ArrayViewMut2::from_shape((1, n), &mut features[..])
                    .ok()
                    .is_some_and(|a| norm.apply(a).is_ok());
                if !ok {
                    self.stats.learn_errors += 1;
                    return;
                }
            }
        }
        let friction_min = r
            .label
            .and_then(|l| l.friction_min)
            .map(|s| s.mean)
            .filter(|_| labels.friction.is_none());
        let chip = Labelled {
            features,
            chip: r.payload.chip,
            labels,
            friction_min,
            source,
        };
        self.stats.labels_learned += 1;
        self.labels_since_refit += 1;
        let Some(bank) = self.bank.as_mut() else {
            self.warmup.push(chip);
            if self.warmup.len() >= self.params.cold_start_chips {
                self.build_first_bank();
            }
            return;
        };
        let p = bank.predict(ArrayView1::from(&chip.features));
        // Online error of what was predicted when the chip was seen.
        let pred = &r.payload.prediction;
        let predicted = pred.vti.to_array();
        let measured = labels.to_array();
        let fused = pred.fused.map_or([None; 3], |f| f.to_array());
        let since_s = self
            .first_frame_ns
            .map_or(0.0, |t0| (r.seen.stamp_ns - t0) as f64 * 1e-9);
        self.online[0].add(predicted, measured);
        self.online[if since_s < ONLINE_SPLIT_S { 1 } else { 2 }].add(predicted, measured);
        self.online[3].add(fused, measured);
        for (sums, span) in self.online_first.iter_mut().zip(ONLINE_FIRST_S) {
            if since_s < span {
                sums.add(predicted, measured);
            }
        }
        self.stats.online_first = self.online_first.map(|s| s.summary());
        let baseline = *self.baseline.get_or_insert_with(|| bank.training_means());
        self.online[4].add(baseline, measured);
        self.stats.online_baseline = self.online[4].summary();
        self.stats.online_error = self.online[0].errors();
        self.stats.online_n = self.online[0].n;
        self.stats.online_early = self.online[1].summary();
        self.stats.online_late = self.online[2].summary();
        self.stats.online_fused = self.online[3].summary();
        if p.known {
            let verdict = match bank.exemplars().get(p.exemplar) {
                Some(e) if self.params.disputes => {
                    self.disputes
                        .observe(p.exemplar, e, &labels, chip.friction_min)
                }
                _ => Default::default(),
            };
            let bounded = match chip.friction_min {
                Some(b) => bank.update_friction_bound(p.exemplar, b),
                None => Ok(()),
            };
            match bounded.and_then(|()| bank.update_tags(p.exemplar, &labels)) {
                Ok(()) => {
                    self.stats.tags_updated += 1;
                    self.version += 1;
                }
                Err(e) => {
                    tracing::warn!("tag update failed: {e}");
                    self.stats.learn_errors += 1;
                }
            }
            // a disputed exemplar takes this drive's labels at once, not at the next refit
            for (kind, values, bounds) in &verdict.retag {
                match bank.retag(p.exemplar, *kind, values, bounds) {
                    Ok(()) => self.stats.retags += 1,
                    Err(e) => {
                        tracing::warn!("re-tagging a disputed exemplar failed: {e}");
                        self.stats.learn_errors += 1;
                    }
                }
            }
            if verdict.disputed_now {
                self.stats.disputes += 1;
                tracing::debug!(exemplar = p.exemplar, "exemplar disputed: re-tagged");
            }
            self.stats.disputed_exemplars = self.disputes.n_disputed();
        } else {
            self.candidate(chip.clone());
        }
        if self.recent.len() >= self.params.recent_chips {
            self.recent.pop_front();
        }
        self.recent.push_back(chip);
    }

    /// An unknown labelled chip: promoted with its near neighbours once there are enough.
    pub(super) fn candidate(&mut self, chip: Labelled) {
        self.stats.candidates += 1;
        let Some(bank) = self.bank.as_mut() else {
            return;
        };
        let t = bank.unknown_threshold();
        let t2 = t * t;
        let near: Vec<usize> = self
            .candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| sq_dist(&c.features, &chip.features) <= t2)
            .map(|(i, _)| i)
            .collect();
        if near.len() + 1 < self.params.promote_count {
            if self.candidates.len() >= self.params.max_candidates {
                self.candidates.pop_front();
                self.stats.dropped_candidates += 1;
            }
            self.candidates.push_back(chip);
            return;
        }
        if bank.exemplars().len() >= self.params.max_exemplars {
            // Full: the group goes to the next refit, which decides what to keep.
            for &i in near.iter().rev() {
                if let Some(c) = self.candidates.remove(i) {
                    self.recent.push_back(c);
                }
            }
            self.refit_forced = true;
            return;
        }
        let mut group: Vec<Labelled> = near
            .iter()
            .rev()
            .filter_map(|&i| self.candidates.remove(i))
            .collect();
        group.push(chip);
        // The medoid stands for the group.
        let medoid = (0..group.len())
            .min_by(|&a, &b| {
                let sa: f32 = group
                    .iter()
                    .map(|g| sq_dist(&g.features, &group[a].features))
                    .sum();
                let sb: f32 = group
                    .iter()
                    .map(|g| sq_dist(&g.features, &group[b].features))
                    .sum();
                sa.total_cmp(&sb)
            })
            .unwrap_or(0);
        let m = group.swap_remove(medoid);
        match bank.add_exemplar(ArrayView1::from(&m.features), m.chip, &m.labels, m.source) {
            Ok(idx) => {
                for g in &group {
                    if let Err(e) = bank.update_tags(idx, &g.labels) {
                        tracing::warn!("tag update failed: {e}");
                        self.stats.learn_errors += 1;
                    }
                }
                self.stats.exemplars_added += 1;
                self.stats.exemplars = bank.exemplars().len();
                self.version += 1;
                tracing::info!(
                    exemplar = idx,
                    chips = group.len() + 1,
                    exemplars = bank.exemplars().len(),
                    "exemplar added"
                );
            }
            Err(e) => {
                tracing::warn!("promoting a candidate failed: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }

    pub(super) fn build_first_bank(&mut self) {
        let chips = std::mem::take(&mut self.warmup);
        let n = chips.len();
        let nf = self.params.features.n_features();
        if n == 0 {
            return;
        }
        let rows = chips.into_iter().map(TrainingRow::from).collect();
        let weights = self.params.features.weights();
        let Ok((training, norm)) = TrainingSet::from_rows(rows, nf, None, weights) else {
            self.stats.learn_errors += 1;
            return;
        };
        let meta = BankMeta {
            feature_config: self.params.features.clone(),
            normalization: norm.clone(),
            provenance: vec![ProvenanceEntry {
                log: self.params.log_name.clone(),
                added: "terramem run: cold start".into(),
                n_chips: n,
            }],
        };
        let clusters = self
            .params
            .cold_start_clusters
            .min(self.params.max_exemplars);
        let params = BankParams::new(clusters)
            .with_seed(self.params.seed)
            .with_max_range(self.params.labels.max_range_m);
        let built = ExemplarBank::build(&training, &params, meta).and_then(|bank| {
            let p = FramePredictor::new(&bank, Learner::Fcm)
                .map_err(|e| BankError::Tree(e.to_string()))?;
            Ok((bank, p))
        });
        match built {
            Ok((bank, predictor)) => {
                self.stats.exemplars_added += bank.exemplars().len() as u64;
                self.stats.exemplars = bank.exemplars().len();
                self.stats.bank_built_ns = Some(self.now_ns);
                tracing::info!(
                    chips = n,
                    exemplars = bank.exemplars().len(),
                    "cold start: first bank built"
                );
                self.bank = Some(bank);
                self.disputes.clear();
                self.norm = Some(norm);
                self.predictor = Some(predictor);
                self.cold = None;
                self.last_refit_ns = Some(self.now_ns);
                self.labels_since_refit = 0;
                self.version += 1;
            }
            Err(e) => {
                tracing::warn!("cold start: building the first bank failed: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }

    pub(super) fn maybe_refit(&mut self) {
        if self.bank.is_none() || self.recent.is_empty() {
            return;
        }
        let last = *self.last_refit_ns.get_or_insert(self.now_ns);
        let since_s = (self.now_ns - last) as f64 * 1e-9;
        let due = (self.refit_forced && since_s >= self.params.min_refit_interval_s)
            || since_s >= self.params.refit_every_s
            || self.labels_since_refit >= self.params.refit_every_labels;
        if !due {
            return;
        }
        if self.job.is_some() {
            // The previous refit is still running: this one is skipped.
            self.stats.refits_skipped += 1;
            self.last_refit_ns = Some(self.now_ns);
            return;
        }
        if self.queue.len() > self.params.learn_per_step {
            // Learning is behind: labelled chips come first, the refit waits.
            self.stats.refits_deferred += 1;
            return;
        }
        self.start_refit();
    }

    /// Re-clusters the exemplars and the recent chips: in a worker thread with
    /// [`super::Refit::Background`] (swapped in by a later step once done), else right now.
    pub(super) fn start_refit(&mut self) {
        let Some(bank) = self.bank.as_ref() else {
            return;
        };
        let rows = self.recent.drain(..).map(TrainingRow::from).collect();
        let Ok(training) = TrainingSet::from_normalised_rows(rows, bank.n_features()) else {
            self.stats.learn_errors += 1;
            return;
        };
        let old: Vec<Vec<f32>> = bank
            .exemplars()
            .iter()
            .map(|e| e.features.clone())
            .collect();
        let target = self
            .params
            .max_exemplars
            .min(old.len().max(self.params.cold_start_clusters));
        let mut next = bank.clone();
        let mut rng = Xoshiro256Plus::seed_from_u64(self.rng.next_u64());
        let work = move || {
            next.refit(&training, target, &mut rng)
                .map(|report| (next, report))
        };
        self.last_refit_ns = Some(self.now_ns);
        self.labels_since_refit = 0;
        self.refit_forced = false;
        if self.params.refit == super::Refit::Background {
            match std::thread::Builder::new()
                .name("terramem-refit".into())
                .spawn(work)
            {
                Ok(handle) => self.job = Some(RefitJob { handle, old }),
                Err(e) => {
                    tracing::warn!("cannot start a refit thread: {e}");
                    self.stats.learn_errors += 1;
                }
            }
        } else {
            let result = work();
            self.apply_refit(old, result);
        }
    }

    /// Swaps in a finished background refit (`wait`: wait for it).
    pub(super) fn poll_refit(&mut self, wait: bool) {
        let done = self
            .job
            .as_ref()
            .is_some_and(|j| wait || j.handle.is_finished());
        if !done {
            return;
        }
        let Some(job) = self.job.take() else { return };
        match job.handle.join() {
            Ok(result) => self.apply_refit(job.old, result),
            Err(_) => {
                tracing::warn!("the refit thread panicked; bank kept as it was");
                self.stats.learn_errors += 1;
            }
        }
    }

    pub(super) fn apply_refit(
        &mut self,
        old: Vec<Vec<f32>>,
        result: Result<(ExemplarBank, crate::bank::FitReport), BankError>,
    ) {
        match result {
            Ok((bank, report)) => {
                let t2 = bank.unknown_threshold().powi(2);
                let new = bank.exemplars();
                let (mut merged, mut retired) = (0u64, 0u64);
                for (i, o) in old.iter().enumerate() {
                    if new.iter().any(|e| e.features == *o) {
                        continue;
                    }
                    let d2 = new
                        .iter()
                        .map(|e| sq_dist(&e.features, o))
                        .fold(f32::INFINITY, f32::min);
                    if d2 <= t2 {
                        merged += 1;
                        tracing::debug!(exemplar = i, "exemplar merged");
                    } else {
                        retired += 1;
                        tracing::debug!(exemplar = i, "exemplar retired");
                    }
                }
                let added = new.iter().filter(|e| !old.contains(&e.features)).count() as u64;
                self.stats.exemplars_merged += merged;
                self.stats.exemplars_retired += retired;
                self.stats.exemplars_added += added;
                self.stats.refits += 1;
                self.stats.exemplars = new.len();
                tracing::info!(
                    exemplars = new.len(),
                    added,
                    merged,
                    retired,
                    iterations = report.n_iterations,
                    "bank refitted"
                );
                self.bank = Some(bank);
                // the exemplars are renumbered; what was disputed was re-tagged already
                self.disputes.clear();
                self.stats.disputed_exemplars = 0;
                self.version += 1;
            }
            Err(e) => {
                tracing::warn!("refit failed, bank kept as it was: {e}");
                self.stats.learn_errors += 1;
            }
        }
    }
}
