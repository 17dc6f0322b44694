//! Self-gravity of every phase on every phase by the octree (`crate::gravity`), on the same
//! trees as the neighbour search; the result joins the slow accelerations of the leapfrog.

use super::loops;
use super::{per_phase, Simulation, PARTICLES_PER_TASK};
use crate::essential::{self, TargetBox};
use crate::gravity::{gravity_on_groups, GravityParams, GravitySums, Softening, Source};
use crate::tree::Tree;
use crate::vec3::Vec3;
use rayon::prelude::*;

/// One phase's own particles as a gravity source with divided memory: their tree, positions,
/// masses and softening lengths.
type OwnSource = (Tree, Vec<Vec3>, Vec<f64>, Vec<f64>);

impl Simulation {
    /// The softening length of every particle of every phase (gas first).
    fn softening_lengths(&self) -> Vec<Vec<f64>> {
        let fixed = self.gravity.as_ref().and_then(|g| g.fixed_h);
        self.phases()
            .map(|p| match fixed {
                Some(eps) => vec![eps; p.len()],
                None => p.h.clone(),
            })
            .collect()
    }

    /// The adaptive-softening correction `G ζ/(2Ω)` of every gas particle (empty unless the
    /// softening is adaptive kernel softening).
    pub(super) fn softening_terms(&self) -> Vec<f64> {
        match &self.gravity {
            Some(prm) if prm.fixed_h.is_none() => match &prm.softening {
                Softening::Kernel(table) => {
                    crate::with_kernel!(self.cfg.sph.kernel, K => loops::softening_term_pass::<K>(
                    &self.particles, &self.tree, &self.domain, table, prm.g, &self.team))
                }
                Softening::Plummer(_) => Vec::new(),
            },
            _ => Vec::new(),
        }
    }

    /// Gravitational acceleration of every particle of every phase from all phases (gas first),
    /// storing the potential in each phase's `phi`. Empty without self-gravity.
    pub(super) fn self_gravity_pass(&mut self) -> Vec<Vec<Vec3>> {
        let Some(prm) = self.gravity.clone() else { return Vec::new() };
        let eps = self.softening_lengths();
        if self.phase_tree(0).halo.is_some() {
            let sums = self.divided_gravity(&prm, &eps);
            return self.store_gravity(sums);
        }
        let trees: Vec<_> = std::iter::once(&self.tree).chain(self.dust.iter().map(|d| &d.tree)).collect();
        let sums: Vec<Vec<GravitySums>> = {
            let phases: Vec<_> = self.phases().collect();
            let sources: Vec<Source> = phases
                .iter()
                .zip(&trees)
                .zip(&eps)
                .map(|((p, tree), h)| Source { tree, x: &p.x, m: &p.m, h })
                .collect();
            let targets: Vec<_> = phases.iter().zip(&trees).zip(&eps).collect();
            per_phase(&self.team, targets, |((p, tree), h)| {
                // this rank's share of the targets, then everyone's
                let mut out = vec![GravitySums::default(); p.len()];
                let groups = self.team.share(tree.active_groups(&mut out, &p.x, h, &p.active), tree, &p.active);
                gravity_on_groups(tree, groups, &p.x, h, &p.active, &sources, &prm);
                self.team.complete(tree, &p.active, &mut out);
                out
            })
        };
        self.store_gravity(sums)
    }

    /// Store each active particle's potential and return every particle's acceleration.
    fn store_gravity(&mut self, sums: Vec<Vec<GravitySums>>) -> Vec<Vec<Vec3>> {
        let mut out = Vec::with_capacity(sums.len());
        for (p, s) in self.phases_mut().zip(sums) {
            (&mut p.phi, &s, &p.active).into_par_iter().with_min_len(PARTICLES_PER_TASK).for_each(
                |(phi, g, &active)| {
                    if active {
                        *phi = g.phi;
                    }
                },
            );
            out.push(s.par_iter().with_min_len(PARTICLES_PER_TASK).map(|g| g.a).collect());
        }
        out
    }

    /// Self-gravity with divided memory (`engine/divided.rs`): the sources are every phase's
    /// own particles, in trees of their own, and the other ranks' locally essential trees for
    /// the boxes of this rank's query groups (`crate::essential`), so the forces agree with
    /// the single process's to the tree's accuracy (its nodes near the cuts differ); the
    /// targets are the own active particles, their results sent to the halo copies.
    fn divided_gravity(&self, prm: &GravityParams, eps: &[Vec<f64>]) -> Vec<Vec<GravitySums>> {
        let (bucket, group) = (self.cfg.sph.bucket_size, self.cfg.sph.group_size);
        let own: Vec<_> = (0..1 + self.dust.len()).map(|k| self.own_particles(k)).collect();
        let mine: Vec<OwnSource> = own
            .iter()
            .enumerate()
            .map(|(k, own)| {
                let (p, plan) = (self.phase(k), self.phase_tree(k).halo.as_ref().expect("a divided tree"));
                let (x, m, h) = (p.x[own.clone()].to_vec(), p.m[own.clone()].to_vec(), eps[k][own.clone()].to_vec());
                (Tree::build_with_keys(&plan.keys[own.clone()], &x, &h, &m, bucket, group), x, m, h)
            })
            .collect();
        let sources: Vec<Source> = mine.iter().map(|(tree, x, m, h)| Source { tree, x, m, h }).collect();
        // the boxes of this rank's query groups: each walk's box is one of them
        let computes: Vec<_> =
            (0..1 + self.dust.len()).map(|k| loops::computed(self.phase_tree(k), &self.phase(k).active)).collect();
        let boxes: Vec<TargetBox> = (0..1 + self.dust.len())
            .flat_map(|k| {
                let (p, tree, active) = (self.phase(k), self.phase_tree(k), &computes[k]);
                tree.groups.iter().filter_map(move |&g| tree.active_extent(g as usize, &p.x, &eps[k], active))
            })
            .collect();
        let (remote, _) = essential::exchange(&self.team, &sources, prm, &boxes);
        let all: Vec<Source> = sources.iter().cloned().chain(remote.iter().map(|t| t.source())).collect();
        (0..1 + self.dust.len())
            .map(|k| {
                let (p, tree) = (self.phase(k), self.phase_tree(k));
                let mut out = vec![GravitySums::default(); p.len()];
                let groups =
                    self.team.share(tree.active_groups(&mut out, &p.x, &eps[k], &computes[k]), tree, &computes[k]);
                gravity_on_groups(tree, groups, &p.x, &eps[k], &computes[k], &all, prm);
                self.team.complete(tree, &p.active, &mut out);
                out
            })
            .collect()
    }
}
