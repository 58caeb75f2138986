//! The background trainer: a worker thread that runs one training job at a time (rayon inside, on
//! its own small thread pool so the message path keeps a core), and hands the result back.
//!
//! The pipeline never waits for a job in live mode: it polls [`Trainer::try_take`] on every
//! message and swaps the new model in (an `Arc` replace) when one is ready. In deterministic mode
//! (replay) it calls [`Trainer::wait`] at a point fixed by stamps, so the swap happens at the same
//! message on every run whatever the machine's speed.

use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use crate::error::{PipelineError, Result};

/// The work of one training job: builds a model (runs on the trainer thread).
pub type JobFn<M> = Box<dyn FnOnce() -> Result<M> + Send + 'static>;

/// Bookkeeping of one job: which trigger made it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobInfo {
    /// Increasing job number.
    pub id: u64,
    /// Stamp (ns) of the message that triggered the job.
    pub trigger_stamp_ns: i64,
    /// Samples in the training set.
    pub n_samples: usize,
}

/// What came back from a job.
#[derive(Debug)]
pub struct TrainOutcome<M> {
    /// The job this answers.
    pub info: JobInfo,
    /// The trained model or the reason it failed.
    pub result: Result<M>,
    /// Wall time spent training (ms); informational only, never part of deterministic output.
    pub train_ms: f64,
}

struct Job<M> {
    info: JobInfo,
    run: JobFn<M>,
}

/// Sets the calling thread's nice value to `nice` (Linux: a thread's own priority); a refusal is
/// logged once per thread and training runs at the normal priority.
fn lower_priority(nice: i32) {
    if nice == 0 {
        return;
    }
    #[cfg(target_os = "linux")]
    if let Err(e) = rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice) {
        tracing::warn!("trainer thread kept its priority (setpriority to nice {nice}: {e})");
    }
    #[cfg(not(target_os = "linux"))]
    tracing::debug!("trainer nice {nice} is applied on Linux only");
}

/// A worker thread running training jobs one at a time.
pub struct Trainer<M: Send + 'static> {
    tx: Option<Sender<Job<M>>>,
    rx: Receiver<TrainOutcome<M>>,
    handle: Option<JoinHandle<()>>,
    in_flight: Option<JobInfo>,
    next_id: u64,
}

impl<M: Send + 'static> Trainer<M> {
    /// Starts the worker thread with a rayon pool of `threads` threads for the jobs, all of them
    /// at nice value `nice` (Linux; 0 leaves them at the process's priority).
    pub fn new(threads: usize, nice: i32) -> Result<Self> {
        let (tx, job_rx) = crossbeam_channel::unbounded::<Job<M>>();
        let (res_tx, rx) = crossbeam_channel::unbounded::<TrainOutcome<M>>();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|i| format!("slipmap-train-{i}"))
            .start_handler(move |_| lower_priority(nice))
            .build()
            .map_err(|e| PipelineError::TrainerStart {
                step: "building the training thread pool",
                source: e.into(),
            })?;
        let handle = std::thread::Builder::new()
            .name("slipmap-trainer".into())
            .spawn(move || {
                lower_priority(nice);
                for job in job_rx.iter() {
                    let t0 = Instant::now();
                    let run = job.run;
                    let result = pool.install(run);
                    let train_ms = t0.elapsed().as_secs_f64() * 1e3;
                    if res_tx
                        .send(TrainOutcome {
                            info: job.info,
                            result,
                            train_ms,
                        })
                        .is_err()
                    {
                        break;
                    }
                }
            })
            .map_err(|e| PipelineError::TrainerStart {
                step: "spawning the trainer thread",
                source: e.into(),
            })?;
        Ok(Self {
            tx: Some(tx),
            rx,
            handle: Some(handle),
            in_flight: None,
            next_id: 0,
        })
    }

    /// The job being trained, if any.
    pub fn in_flight(&self) -> Option<JobInfo> {
        self.in_flight
    }

    /// Starts a job unless one is running (returns its info, or `None` when busy).
    pub fn submit(
        &mut self,
        trigger_stamp_ns: i64,
        n_samples: usize,
        run: JobFn<M>,
    ) -> Result<Option<JobInfo>> {
        if self.in_flight.is_some() {
            return Ok(None);
        }
        let info = JobInfo {
            id: self.next_id,
            trigger_stamp_ns,
            n_samples,
        };
        self.next_id += 1;
        let tx = self.tx.as_ref().ok_or_else(|| PipelineError::TrainerGone {
            reason: "trainer shut down".into(),
        })?;
        tx.send(Job { info, run })
            .map_err(|_| PipelineError::TrainerGone {
                reason: "the trainer thread exited (a job panicked?)".into(),
            })?;
        self.in_flight = Some(info);
        Ok(Some(info))
    }

    /// The finished job's outcome, if one is ready (never blocks).
    pub fn try_take(&mut self) -> Option<TrainOutcome<M>> {
        let out = self.rx.try_recv().ok()?;
        self.in_flight = None;
        Some(out)
    }

    /// Blocks until the running job finishes and returns its outcome (`None` when idle).
    pub fn wait(&mut self) -> Result<Option<TrainOutcome<M>>> {
        if self.in_flight.is_none() {
            return Ok(None);
        }
        let out = self.rx.recv().map_err(|_| PipelineError::TrainerGone {
            reason: "the trainer thread exited (a job panicked?)".into(),
        })?;
        self.in_flight = None;
        Ok(Some(out))
    }
}

impl<M: Send + 'static> Drop for Trainer<M> {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_job_at_a_time_and_results_come_back() {
        let mut t: Trainer<usize> = Trainer::new(1, 10).unwrap();
        let (gate_tx, gate_rx) = crossbeam_channel::bounded::<()>(0);
        let a = t
            .submit(
                5,
                10,
                Box::new(move || {
                    gate_rx.recv().ok();
                    Ok(42)
                }),
            )
            .unwrap()
            .unwrap();
        assert_eq!(a.id, 0);
        assert!(
            t.submit(6, 11, Box::new(|| Ok(1))).unwrap().is_none(),
            "busy trainer refuses"
        );
        assert!(t.try_take().is_none(), "job is blocked, nothing ready");
        gate_tx.send(()).unwrap();
        let out = t.wait().unwrap().unwrap();
        assert_eq!(out.info, a);
        assert_eq!(out.result.unwrap(), 42);
        assert!(t.wait().unwrap().is_none());
        let b = t
            .submit(
                7,
                12,
                Box::new(|| Err(PipelineError::Training { reason: "x".into() })),
            )
            .unwrap()
            .unwrap();
        assert_eq!(b.id, 1);
        assert!(t.wait().unwrap().unwrap().result.is_err());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn jobs_run_at_the_trainer_nice_value() {
        let own =
            || rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap_or(-99);
        let caller = own();
        let mut t: Trainer<i32> = Trainer::new(1, 10).unwrap();
        t.submit(1, 1, Box::new(move || Ok(own())))
            .unwrap()
            .unwrap();
        let nice = t.wait().unwrap().unwrap().result.unwrap();
        assert!(nice >= 10, "trainer job at nice {nice}");
        assert_eq!(own(), caller, "the calling thread keeps its priority");
        let mut t: Trainer<i32> = Trainer::new(1, 0).unwrap();
        t.submit(1, 1, Box::new(move || Ok(own())))
            .unwrap()
            .unwrap();
        assert_eq!(t.wait().unwrap().unwrap().result.unwrap(), caller);
    }
}
