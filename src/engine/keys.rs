//! What enters each stage's cache key, in one place (change a stage's VERSION when this list
//! changes for it). Both the engine (to run) and `status` / `cache why` (to explain without
//! running) derive keys from here, so they can never disagree.
//!
//! | stage | parameters | inputs |
//! |---|---|---|
//! | eigenbasis | `[eigenbasis]` | mesh content digest |
//! | geodesics | `[geodesics]` | mesh content digest |
//! | shot | `[shot]` | mesh content digest |
//! | initial_map (SHOT) | method | both shapes' SHOT outputs |
//! | initial_map (fit) | method, `[descriptor_fit]` | both shapes' eigenbasis outputs |
//! | algorithm1 | `[refine]` | initial map, both eigenbases, both geodesic matrices |
//! | zoomout | `[zoomout]` | initial map, both eigenbases |
//!
//! Inputs are digests of the upstream *outputs*, never of upstream keys: a recomputation
//! that reproduces the same bytes leaves everything downstream valid.

use super::edge_stages::{InitialMap, InitialMapParams};
use super::{describe, EngineError};
use crate::pipeline::config::InitKind;
use cycomatch_cache::{Digest, KeyDescription};
use cycomatch_stages::eigen::EigenbasisStage;
use cycomatch_stages::fmap::algorithm1::Algorithm1;
use cycomatch_stages::fmap::zoomout::ZoomOut;
use cycomatch_stages::fmap::{Algorithm1Params, DescriptorFitParams, ZoomOutParams};
use cycomatch_stages::geodesic::{GeodesicParams, Geodesics};
use cycomatch_stages::shot::{Shot, ShotParams};

pub fn eigenbasis(
    mesh: Digest,
    p: &cycomatch_stages::eigen::EigenParams,
) -> Result<KeyDescription, EngineError> {
    Ok(describe::<EigenbasisStage>(p)?.input("mesh", mesh))
}

pub fn geodesics(mesh: Digest, p: &GeodesicParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Geodesics>(p)?.input("mesh", mesh))
}

pub fn shot(mesh: Digest, p: &ShotParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Shot>(p)?.input("mesh", mesh))
}

pub fn initial_shot(
    source_shot: Digest,
    target_shot: Digest,
) -> Result<KeyDescription, EngineError> {
    let params = InitialMapParams {
        method: InitKind::Shot,
        descriptor_fit: None,
    };
    Ok(describe::<InitialMap>(&params)?
        .input("source_shot", source_shot)
        .input("target_shot", target_shot))
}

pub fn initial_fit(
    source_eigen: Digest,
    target_eigen: Digest,
    fit: &DescriptorFitParams,
) -> Result<KeyDescription, EngineError> {
    let params = InitialMapParams {
        method: InitKind::DescriptorFit,
        descriptor_fit: Some(fit.clone()),
    };
    Ok(describe::<InitialMap>(&params)?
        .input("source_eigen", source_eigen)
        .input("target_eigen", target_eigen))
}

pub struct PairDigests {
    pub initial: Digest,
    pub source_eigen: Digest,
    pub target_eigen: Digest,
}

pub fn algorithm1(
    d: &PairDigests,
    source_geo: Digest,
    target_geo: Digest,
    p: &Algorithm1Params,
) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Algorithm1>(p)?
        .input("initial", d.initial)
        .input("source_eigen", d.source_eigen)
        .input("target_eigen", d.target_eigen)
        .input("source_geodesics", source_geo)
        .input("target_geodesics", target_geo))
}

pub fn zoomout(d: &PairDigests, p: &ZoomOutParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<ZoomOut>(p)?
        .input("initial", d.initial)
        .input("source_eigen", d.source_eigen)
        .input("target_eigen", d.target_eigen))
}
