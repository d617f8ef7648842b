//! Independent jobs on a few threads, results in job order: thread `t` takes
//! jobs `t, t + T, t + 2T, …`, and every result goes back to its job's slot,
//! so the output (and anything reduced from it in order) is the same for any
//! thread count.

/// `f(i, &jobs[i])` for every job on `threads` threads (at least one, at most
/// one per job), returned in job order. A panic in a worker is re-raised.
pub fn map_in_order<J, R, F>(jobs: &[J], threads: usize, f: F) -> Vec<R>
where
    J: Sync,
    R: Send,
    F: Fn(usize, &J) -> R + Sync,
{
    let threads = threads.max(1).min(jobs.len().max(1));
    let mut slots: Vec<Option<R>> = (0..jobs.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                scope.spawn(move || {
                    jobs.iter()
                        .enumerate()
                        .skip(t)
                        .step_by(threads)
                        .map(|(i, j)| (i, f(i, j)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            match h.join() {
                Ok(v) => {
                    for (i, r) in v {
                        slots[i] = Some(r);
                    }
                }
                Err(p) => std::panic::resume_unwind(p),
            }
        }
    });
    // Every slot is filled: each index is taken by exactly one thread.
    slots.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::map_in_order;

    #[test]
    fn results_are_in_job_order_for_any_thread_count() {
        let jobs: Vec<u64> = (0..37).collect();
        let one = map_in_order(&jobs, 1, |i, j| (i as u64) * 1000 + j * j);
        for t in [2, 3, 8, 64] {
            assert_eq!(
                map_in_order(&jobs, t, |i, j| (i as u64) * 1000 + j * j),
                one
            );
        }
        assert_eq!(one.len(), 37);
        assert!(map_in_order(&[] as &[u64], 4, |_, j| *j).is_empty());
    }
}
