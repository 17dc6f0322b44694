//! Dynamic, largest-first scheduling of query-group work over the thread pool.
//!
//! Graham's (1969) longest-processing-time-first rule: tasks taken from one shared queue in
//! order of decreasing cost leave the threads at most one small task apart at the end of a
//! loop. A block step ends with a few dozen active groups of very different cost (a group of 64
//! active particles next to groups of one or two), and every loop over them ends in a barrier:
//! rayon's recursive halving hands each thread a contiguous run of groups that is split again
//! only when stolen, so the last run can hold a quarter of the loop's work while the other thread
//! waits. The queue removes that wait; results stay in the groups' own order, so they do not
//! depend on the number of threads or on which thread took which group.

use crate::tree::{GroupWork, Tree};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The number of particles a loop computes in `group`: its active ones (all with an empty
/// `active`), the cost by which [`map_groups`] orders the groups.
pub fn group_cost(tree: &Tree, group: u32, active: &[bool]) -> usize {
    let node = &tree.nodes[group as usize];
    let range = node.start as usize..node.end as usize;
    if active.is_empty() {
        range.len()
    } else {
        active[range].iter().filter(|&&a| a).count()
    }
}

/// `f(scratch, item)` for every group of `work`, with one `init()` scratch per thread, the
/// groups taken largest first (by [`group_cost`] over `tree` and `active`) from a shared
/// queue; the results in the order of `work`.
pub fn map_groups<'a, T, S, R>(
    work: Vec<GroupWork<'a, T>>,
    tree: &Tree,
    active: &[bool],
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, GroupWork<'a, T>) -> R + Sync,
) -> Vec<R>
where
    T: Send,
    R: Send,
{
    let n = work.len();
    let threads = rayon::current_num_threads().min(n);
    if threads <= 1 {
        let mut scratch = init();
        return work.into_iter().map(|w| f(&mut scratch, w)).collect();
    }
    let cost: Vec<usize> = work.iter().map(|w| group_cost(tree, w.0, active)).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(cost[i]));
    let items: Vec<Mutex<Option<GroupWork<'a, T>>>> = work.into_iter().map(|w| Mutex::new(Some(w))).collect();
    let results: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    (0..threads).into_par_iter().for_each(|_| {
        let mut scratch = init();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(&i) = order.get(k) else { break };
            let item = items[i].lock().expect("a group's work").take().expect("each group is taken once");
            let r = f(&mut scratch, item);
            *results[i].lock().expect("a group's result") = Some(r);
        }
    });
    results.into_iter().map(|r| r.into_inner().expect("a group's result").expect("every group ran")).collect()
}

/// [`map_groups`] without results.
pub fn for_each_group<'a, T, S>(
    work: Vec<GroupWork<'a, T>>,
    tree: &Tree,
    active: &[bool],
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, GroupWork<'a, T>) + Sync,
) where
    T: Send,
{
    map_groups(work, tree, active, init, f);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tree::morton_sort;

    #[test]
    fn every_group_runs_once_and_results_keep_the_groups_order() {
        let n = 2000;
        let x: Vec<[f64; 3]> = (0..n)
            .map(|i| [(i as f64 * 0.618).fract(), (i as f64 * 0.414).fract(), (i as f64 * 0.732).fract()])
            .collect();
        let (order, keys) = morton_sort(&x);
        let x: Vec<_> = order.iter().map(|&i| x[i as usize]).collect();
        let tree = Tree::build_with_keys(&keys, &x, &vec![0.01; n], &vec![1.0; n], 8, 32);
        let active: Vec<bool> = (0..n).map(|i| i % 7 == 0 || (500..700).contains(&i)).collect();
        let mut out = vec![0usize; n];
        let work = tree.active_groups(&mut out, &x, &vec![0.01; n], &active);
        let groups: Vec<u32> = work.iter().map(|w| w.0).collect();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        let ran = pool.install(|| {
            map_groups(
                work,
                &tree,
                &active,
                || 0usize,
                |count, (g, _, chunk)| {
                    *count += 1;
                    chunk.iter_mut().for_each(|c| *c += 1);
                    g
                },
            )
        });
        assert_eq!(ran, groups, "results in the order of the work");
        // every particle of an active group was written exactly once
        let written = out.iter().filter(|&&c| c == 1).count();
        let in_groups: usize = groups.iter().map(|&g| group_cost(&tree, g, &[])).sum();
        assert_eq!(written, in_groups);
        assert!(out.iter().all(|&c| c <= 1));
    }
}
