//! A pair of large shapes through sampled geodesics (`[geodesics] samples = N`,
//! docs/algorithm.md §2b): the per-shape stages through the cache (the eigenbasis on the full
//! mesh, the sampled geodesics), then the pair's stages on the farthest-point samples
//! (`fmap::sampled`; SHOT computed at the samples only), the final functional map extended
//! to every vertex, and with ground truth
//! the exact geodesic error at the source's samples.
//!
//! The edge stages here are not cached entries (the engine's edge stages read full
//! matrices); they cost what a pair of s-vertex shapes costs, seconds at s = 2000.

use super::{FunctionalMap, Pair, PairErrors, PairInit, PairRefiner, PairResult};
use crate::engine::stages::start_selection::StartChoice;
use crate::stages::eval;
use crate::stages::fmap::multistart::{self, StartSelection};
use crate::stages::fmap::sampled::{extend_by_cells, extend_map, SampledBasis};
use crate::stages::fmap::{self, DistanceMatrix, FitShape};
use crate::stages::geodesic::{DistanceOracle, GeodesicMethod, PairDistances, SampledGeodesics};
use crate::stages::knn;
use crate::stages::shot;
use std::collections::BTreeMap;

/// One shape's view at its samples.
struct AtSamples {
    basis: SampledBasis,
    distances: Vec<f32>,
    samples: Vec<u32>,
    nearest: Vec<u32>,
}

impl AtSamples {
    fn matrix(&self) -> DistanceMatrix<'_> {
        DistanceMatrix::new(self.samples.len(), &self.distances).expect("s × s")
    }
}

/// A refined or initial map between the samples, with its functional map when it has one.
struct SampleMap {
    map: Vec<u32>,
    fmap: Option<faer::Mat<f64>>,
    rounds: Option<Vec<fmap::algorithm1::IterationReport>>,
}

pub(super) fn attempt(pair: &Pair) -> anyhow::Result<PairResult> {
    let (engine, sa, sb, config) = (pair.engine, pair.sa, pair.sb, pair.config);
    anyhow::ensure!(
        pair.refiner != PairRefiner::Zoomout,
        "geodesics.samples: the sampled path refines with Algorithm 1 (or not at all); \
         ZoomOut is not wired to it yet"
    );
    let s = config.geodesics.samples;
    let k = config.refine.k;
    anyhow::ensure!(
        pair.refiner != PairRefiner::Algorithm1 || s >= 2 * k,
        "geodesics.samples = {s} is too few for refine.k = {k}: the landmark map needs at \
         least k landmarks among the samples; use samples ≥ 2k"
    );
    let (ea, eb) = (
        engine.eigenbasis(sa, &config.eigenbasis)?,
        engine.eigenbasis(sb, &config.eigenbasis)?,
    );
    let (ga, gb) = (
        engine.sampled_geodesics(sa, &config.geodesics)?,
        engine.sampled_geodesics(sb, &config.geodesics)?,
    );
    engine.verify_inputs(&[
        &ea.provenance,
        &eb.provenance,
        &ga.provenance,
        &gb.provenance,
    ])?;
    let (full_a, full_b) = (ea.spectrum(), eb.spectrum());
    let at = |full: &fmap::Spectrum,
              g: &crate::engine::stages::sampled_geodesics::SampledGeodesicArtifact| {
        let v = g.view();
        AtSamples {
            basis: SampledBasis::restrict(full, v.samples(), v.cell_areas(full.mass)),
            distances: v.among_samples(),
            samples: v.samples().to_vec(),
            nearest: v.nearest().to_vec(),
        }
    };
    let (a, b) = (at(&full_a, &ga), at(&full_b, &gb));
    let (ra, rb) = (a.basis.spectrum(), b.basis.spectrum());
    // SHOT at the samples only (not a cache entry: at 63k vertices all descriptors cost a
    // minute of CPU, the samples' a second).
    let needs_shot = matches!(pair.init, PairInit::Shot | PairInit::FitAndShot);
    let descriptors = if needs_shot {
        let at = |shape: &crate::engine::ShapeInput, samples: &[u32]| {
            shot::shot_at(&shape.mesh, &config.shot, samples)
                .map(|d| faer::Mat::from_fn(d.n, d.dim, |r, c| d.row(r)[c]))
        };
        Some((at(sa, &a.samples)?, at(sb, &b.samples)?))
    } else {
        None
    };
    let shot_start = || -> anyhow::Result<SampleMap> {
        let (da, db) = descriptors.as_ref().expect("SHOT computed");
        Ok(SampleMap {
            map: knn::nearest_neighbors(da.as_ref(), db.as_ref())?,
            fmap: None,
            rounds: None,
        })
    };
    let fit_start = || -> anyhow::Result<SampleMap> {
        let f = &config.descriptor_fit;
        let c = fmap::fit::fitted_map(
            &FitShape {
                spectrum: full_a,
                mesh: &sa.mesh,
            },
            &FitShape {
                spectrum: full_b,
                mesh: &sb.mesh,
            },
            f,
        )?;
        let upsample_to = f.upsample_to.min(ra.k()).min(rb.k());
        let (c, map) = if upsample_to > c.nrows() {
            fmap::zoomout::upsample(&ra, &rb, c, upsample_to, f.upsample_step)?
        } else {
            let map = fmap::fmap_to_pointmap(&ra, &rb, c.as_ref(), None)?;
            (c, map)
        };
        Ok(SampleMap {
            map,
            fmap: Some(c),
            rounds: None,
        })
    };
    let given_start = |map: &[u32]| SampleMap {
        // Each source sample's given image, as the target sample of its cell.
        map: a
            .samples
            .iter()
            .map(|&v| b.nearest[map[v as usize] as usize])
            .collect(),
        fmap: None,
        rounds: None,
    };
    let (initial, alternative) = match pair.init {
        PairInit::Given(map) => (given_start(&sa.map_from_input(sb, map)), None),
        PairInit::Shot => (shot_start()?, None),
        PairInit::DescriptorFit => (fit_start()?, None),
        PairInit::FitAndShot => (fit_start()?, Some(shot_start()?)),
    };
    let refine = |start: &SampleMap| -> anyhow::Result<SampleMap> {
        let r = fmap::refine(&ra, &rb, a.matrix(), b.matrix(), &start.map, &config.refine)?;
        Ok(SampleMap {
            map: r.map,
            fmap: Some(r.fmap),
            rounds: Some(r.iterations),
        })
    };
    let mut start_choice = None;
    let refined = match pair.refiner {
        PairRefiner::Algorithm1 => {
            let first = refine(&initial)?;
            match &alternative {
                None => Some(first),
                Some(second_start) => {
                    let second = refine(second_start)?;
                    let (chosen, choice) = choose(pair, &a, &b, &descriptors, [&first, &second])?;
                    start_choice = Some(choice);
                    Some(if chosen == 0 { first } else { second })
                }
            }
        }
        _ => None,
    };
    let initial_used = match (&start_choice, &alternative) {
        (Some(c), Some(alt)) if c.chosen == 1 => alt,
        _ => &initial,
    };
    let last = refined.as_ref().unwrap_or(initial_used);
    let final_map = match &last.fmap {
        Some(c) => extend_map(&full_a, &full_b, &sb.mesh, &b.samples, c.as_ref())?,
        None => extend_by_cells(&last.map, &a.nearest, &b.samples),
    };
    let initial_map = extend_by_cells(&initial_used.map, &a.nearest, &b.samples);
    let errors = match pair.truth {
        Some(truth) => Some(errors(
            pair,
            &a,
            gb.diameter,
            truth,
            &final_map,
            &initial_map,
        )?),
        None => None,
    };
    Ok(PairResult {
        map: sa.map_to_input(sb, &final_map),
        initial_map: sa.map_to_input(sb, &initial_map),
        fmap: last.fmap.as_ref().map(|m| FunctionalMap {
            rows: m.nrows(),
            cols: m.ncols(),
            row_major: crate::engine::artifacts::row_major(m.as_ref()),
        }),
        rounds: last.rounds.clone(),
        start_choice,
        errors,
        orientation_agreement: fmap::orientation_agreement::orientation_agreement(
            &sa.mesh, &sb.mesh, &final_map,
        ),
        stages: BTreeMap::new(),
        repaired: Vec::new(),
        warnings: Vec::new(),
        seconds: 0.0,
    })
}

/// Which of the two refined maps to keep, by `pairwise.start_selection` on the samples (as
/// the engine's `start_selection` stage does on the vertices).
fn choose(
    pair: &Pair,
    a: &AtSamples,
    b: &AtSamples,
    descriptors: &Option<(faer::Mat<f32>, faer::Mat<f32>)>,
    maps: [&SampleMap; 2],
) -> anyhow::Result<(usize, StartChoice)> {
    let criterion = pair.config.pairwise.start_selection;
    let (ra, rb) = (a.basis.spectrum(), b.basis.spectrum());
    let coverages: Vec<f64> = maps
        .iter()
        .map(|m| multistart::coverage(&m.map, b.samples.len()))
        .collect();
    let distortions = || -> anyhow::Result<Vec<f64>> {
        maps.iter()
            .map(|m| {
                multistart::mean_distortion(
                    ra.mass,
                    rb.mass,
                    a.matrix(),
                    b.matrix(),
                    &m.map,
                    pair.config.refine.lmd,
                )
                .map_err(Into::into)
            })
            .collect()
    };
    let shot = || -> anyhow::Result<Vec<f64>> {
        let (da, db) = descriptors.as_ref().expect("SHOT computed for two starts");
        maps.iter()
            .map(|m| {
                multistart::shot_distance(da.as_ref(), db.as_ref(), ra.mass, &m.map)
                    .map_err(Into::into)
            })
            .collect()
    };
    let scores: Vec<f64> = match criterion {
        StartSelection::Coverage => coverages.iter().map(|c| -c).collect(),
        StartSelection::Distortion => distortions()?,
        StartSelection::ShotAgreement => shot()?,
        StartSelection::Combined => {
            multistart::combined_scores(&distortions()?, &shot()?, &coverages)
        }
    };
    let chosen = multistart::choose_start(&scores)?;
    Ok((
        chosen,
        StartChoice {
            chosen,
            criterion,
            scores,
            coverages,
        },
    ))
}

/// The geodesic errors at the source's samples: the ground-truth pairs whose source vertex is
/// a sample (all pairs when none is), each distance exact, marched on the target from the
/// true targets (and from the symmetric ones, for the flip rate).
fn errors(
    pair: &Pair,
    a: &AtSamples,
    target_diameter: f64,
    truth: &super::PairTruth,
    final_map: &[u32],
    initial_map: &[u32],
) -> anyhow::Result<PairErrors> {
    let (sa, sb) = (pair.sa, pair.sb);
    let mut is_sample = vec![false; sa.mesh.n_vertices()];
    a.samples.iter().for_each(|&v| is_sample[v as usize] = true);
    let at_samples = |pairs: &[(u32, u32)]| -> Vec<(u32, u32)> {
        let kept: Vec<_> = pairs
            .iter()
            .copied()
            .filter(|&(x, _)| is_sample[x as usize])
            .collect();
        if kept.is_empty() {
            pairs.to_vec()
        } else {
            kept
        }
    };
    let pairs = at_samples(&truth.pairs);
    let symmetric = truth.symmetric.as_deref().map(at_samples);
    let area = sb.mesh.total_area();
    let n = sa.mesh.n_vertices();
    let oracle: Box<dyn DistanceOracle> =
        if pair.config.geodesics.method == GeodesicMethod::FastMarching {
            // Each needed distance by a march from the true target stopped at the image:
            // exact, and covering only the ball of the error (at 63k vertices a full march
            // per point cost more than the rest of the pair).
            let mut needed: Vec<(u32, u32)> = Vec::new();
            for map in [final_map, initial_map] {
                needed.extend(pairs.iter().map(|&(x, t)| (t, map[x as usize])));
            }
            needed.extend(
                symmetric
                    .iter()
                    .flatten()
                    .map(|&(x, t)| (t, final_map[x as usize])),
            );
            Box::new(PairDistances::compute(&sb.mesh, &needed)?)
        } else {
            // Edge Dijkstra: whole rows from the true targets.
            let mut sources: Vec<u32> = pairs
                .iter()
                .chain(symmetric.iter().flatten())
                .map(|&(_, t)| t)
                .collect();
            sources.sort_unstable();
            sources.dedup();
            Box::new(SampledGeodesics::compute(
                &sb.mesh,
                pair.config.geodesics.method,
                sources,
            )?)
        };
    let error = |map: &[u32], pairs: &[(u32, u32)]| {
        eval::geodesic_error(map, pairs, n, oracle.as_ref(), target_diameter, area)
    };
    let e = error(final_map, &pairs)?;
    let e0 = error(initial_map, &pairs)?;
    let flip_rate = match &symmetric {
        Some(sym) => Some(eval::flip_rate(
            &e.per_point,
            &error(final_map, sym)?.per_point,
        )),
        None => None,
    };
    Ok(PairErrors {
        mean_error_diameter: e.mean_error_diameter,
        mean_error_sqrt_area: e.mean_error_sqrt_area,
        initial_mean_error_diameter: e0.mean_error_diameter,
        flip_rate,
    })
}
