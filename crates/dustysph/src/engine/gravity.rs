//! Self-gravity of every phase on every phase by the octree (`crate::gravity`), on the same
//! trees as the neighbour search; the result joins the slow accelerations of the leapfrog.

use super::loops;
use super::{per_phase, Simulation, PARTICLES_PER_TASK};
use crate::gravity::{gravity_on_groups, GravitySums, Softening, Source};
use crate::vec3::Vec3;
use rayon::prelude::*;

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
}
