//! The receive task's event loop: each [`Event`] (a tactile message, a joint state, a tick,
//! a parameter set, a signal) handled by a function of its own, until shutdown or an input
//! ends.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use futures::stream::{FusedStream, StreamExt};
use ros2_client::{MessageInfo, ReadError, RmwRequestId};
use tactile_driver::wire::{Decoded, JointStateSeed, SensStreamSeed};
use tokio::time::{Interval, MissedTickBehavior};

use super::diagnostics::PeriodCounts;
use super::inference::lock;
use super::setup::{follow_clock, Daemon, Endpoints, ReceiveTask};
use crate::dds::{self, Shutdown};
use crate::tare::TriggerRequest;

type Sample = Result<(Decoded, MessageInfo), ReadError>;
type TareRequest = Result<(RmwRequestId, TriggerRequest), ReadError>;

/// What the receive task waits for.
enum Event {
    /// A tactile message read into the tactile view.
    Tactile(Decoded),
    /// A joint state read into the joint view.
    Joint(Decoded),
    /// A sample that could not be read.
    ReadError {
        input: &'static str,
        error: ReadError,
    },
    /// Time for `/diagnostics`.
    DiagnosticsTick,
    /// Every 100 ms: subscriber counts, and whether to stop.
    HousekeepingTick,
    /// A `~/tare` request.
    Tare(RmwRequestId),
    /// A `~/tare` request that could not be read.
    BadTareRequest(ReadError),
    /// `use_sim_time` set at run time.
    UseSimTime(bool),
    /// `calibration_drift_tau_s` set at run time.
    DriftTimeConstant(Option<f64>),
    /// SIGHUP: reload the model files.
    Reload,
    /// An input's stream ended: the node leaves.
    InputClosed,
}

/// The timers and signal the loop waits on beside the streams.
struct Triggers {
    hangup: tokio::signal::unix::Signal,
    diagnostics: Interval,
    housekeeping: Interval,
    tare_open: bool,
    sim_open: bool,
    drift_open: bool,
}

impl Daemon {
    /// Handles events until `shutdown` is set or an input ends.
    pub(crate) async fn event_loop(&mut self, shutdown: &Shutdown) -> crate::Result<()> {
        // The streams borrow the subscriptions and the server while the handlers change the
        // rest of the daemon.
        let Daemon {
            endpoints, task, ..
        } = self;
        let mut diagnostics = tokio::time::interval(task.reports.period);
        diagnostics.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut triggers = Triggers {
            hangup: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())
                .map_err(|e| crate::RosError::io("SIGHUP handler", e))?,
            diagnostics,
            housekeeping: tokio::time::interval(Duration::from_millis(100)),
            tare_open: true,
            sim_open: true,
            drift_open: true,
        };
        let Endpoints {
            inputs,
            tare_server,
        } = &*endpoints;
        let mut tactile = Box::pin(inputs.tactile.async_stream_seed(SensStreamSeed::new(
            inputs.tactile_view.clone(),
            inputs.limits,
        )));
        let mut joint = Box::pin(inputs.joint.async_stream_seed(JointStateSeed::new(
            inputs.joint_view.clone(),
            inputs.limits,
        )));
        let mut tare = Box::pin(tare_server.receive_request_stream());
        loop {
            let event = task
                .next_event(&mut triggers, &mut tactile, &mut joint, &mut tare)
                .await;
            match event {
                Event::Tactile(decoded) => task.on_tactile(endpoints, decoded),
                Event::Joint(decoded) => task.on_joint(endpoints, decoded),
                Event::ReadError { input, error } => {
                    task.receive.read_errors += 1;
                    tracing::debug!("{input} read error: {error:?}");
                }
                Event::DiagnosticsTick => task.publish_diagnostics(),
                Event::HousekeepingTick => {
                    task.count_subscribers();
                    if shutdown.is_set() {
                        break;
                    }
                }
                Event::Tare(id) => task.on_tare(endpoints, id),
                Event::BadTareRequest(e) => {
                    tracing::warn!("{}: bad request: {e:?}", task.topics.tare_service)
                }
                Event::UseSimTime(on) => task.on_use_sim_time(on),
                Event::DriftTimeConstant(tau) => task.on_drift_time_constant(tau),
                Event::Reload => {
                    // Load and check off the receive task; the inference thread swaps.
                    let reload = task.reports.reload.clone();
                    tokio::task::spawn_blocking(move || reload.reload_files());
                }
                Event::InputClosed => break,
            }
        }
        Ok(())
    }
}

impl ReceiveTask {
    /// The next event. In this order, not at random (tokio's default): the rare ticks first,
    /// then every joint state that is waiting before the next tactile message, so that after
    /// a stall (a burst of both) each frame pairs with the newest joint state that had
    /// arrived, instead of with one from before the stall that may have gone stale meanwhile.
    async fn next_event<T, J, R>(
        &mut self,
        triggers: &mut Triggers,
        tactile: &mut T,
        joint: &mut J,
        tare: &mut R,
    ) -> Event
    where
        T: FusedStream<Item = Sample> + Unpin,
        J: FusedStream<Item = Sample> + Unpin,
        R: FusedStream<Item = TareRequest> + Unpin,
    {
        let settings = &mut self.settings;
        loop {
            tokio::select! {
                biased;
                _ = triggers.hangup.recv() => return Event::Reload,
                _ = triggers.diagnostics.tick() => return Event::DiagnosticsTick,
                _ = triggers.housekeeping.tick() => return Event::HousekeepingTick,
                r = tare.next(), if triggers.tare_open => match r {
                    Some(Ok((id, _request))) => return Event::Tare(id),
                    Some(Err(e)) => return Event::BadTareRequest(e),
                    None => triggers.tare_open = false,
                },
                r = settings.use_sim_time.changed(), if triggers.sim_open => match r {
                    Ok(()) => return Event::UseSimTime(*settings.use_sim_time.borrow_and_update()),
                    Err(_) => triggers.sim_open = false,
                },
                r = settings.drift_time_constant.changed(), if triggers.drift_open => match r {
                    Ok(()) => {
                        let tau = *settings.drift_time_constant.borrow_and_update();
                        return Event::DriftTimeConstant(tau);
                    }
                    Err(_) => triggers.drift_open = false,
                },
                r = joint.next() => return match r {
                    Some(Ok((decoded, _))) => Event::Joint(decoded),
                    Some(Err(error)) => Event::ReadError { input: "joint", error },
                    None => Event::InputClosed,
                },
                r = tactile.next() => return match r {
                    Some(Ok((decoded, _))) => Event::Tactile(decoded),
                    Some(Err(error)) => Event::ReadError { input: "tactile", error },
                    None => Event::InputClosed,
                },
            }
        }
    }

    /// A tactile message: a frame (when the driver makes one) stamped in ROS time and
    /// queued for inference; the latency counts from here.
    fn on_tactile(&mut self, endpoints: &Endpoints, decoded: Decoded) {
        let received = Instant::now();
        let stamp = dds::wall_ns();
        let _s = tracing::debug_span!("frame", input = "tactile").entered();
        let r = &mut self.receive;
        let view = lock(&endpoints.inputs.tactile_view);
        let made = r
            .driver
            .on_tactile_view_into(stamp, decoded.0, &view, &mut r.frame)
            .is_ok();
        drop(view);
        r.tare.after_message(&r.driver);
        if made {
            if r.clock.is_sim() {
                // Outputs in ROS time; the driver paired on the arrival times.
                r.frame.stamp_ns = r.clock.now_ns();
            }
            self.reports.diagnostics.stale.observe(&r.frame.data);
            r.queue.push(&r.frame, received);
        }
    }

    /// A joint state, kept by the driver for the next tactile message.
    fn on_joint(&mut self, endpoints: &Endpoints, decoded: Decoded) {
        let stamp = dds::wall_ns();
        let view = lock(&endpoints.inputs.joint_view);
        let _ = self
            .receive
            .driver
            .on_joint_state_view(stamp, decoded.0, &view);
    }

    fn publish_diagnostics(&mut self) {
        let r = &self.receive;
        let reports = &mut self.reports;
        let counts = PeriodCounts {
            stats: r.driver.stats(),
            queue_dropped: r.queue.dropped(),
            published: self.status.published.load(Ordering::SeqCst),
            read_errors: r.read_errors,
        };
        let mut msg = reports.diagnostics.make(counts, &reports.inference);
        reports.health.annotate(&mut msg, &r.driver, dds::wall_ns());
        reports.reload.annotate(&mut msg);
        r.tare.annotate(&mut msg, &r.driver);
        if let Err(e) = reports.publisher.publish(msg) {
            tracing::warn!("diagnostics publish failed: {e:?}");
        }
    }

    fn count_subscribers(&self) {
        let count = |topic: &str| self.node.subscription_count(topic);
        let status = &self.status;
        let inference = count(&self.topics.inference);
        status
            .inference_subscribers
            .store(inference, Ordering::SeqCst);
        let object = count(&self.topics.object);
        status.object_subscribers.store(object, Ordering::SeqCst);
    }

    fn on_tare(&mut self, endpoints: &Endpoints, id: RmwRequestId) {
        let r = &mut self.receive;
        let response = r.tare.request(&mut r.driver);
        if let Err(e) = endpoints.tare_server.send_response(id, response) {
            tracing::warn!("{}: response not sent: {e:?}", self.topics.tare_service);
        }
    }

    /// `use_sim_time` set: the `/clock` reader made or dropped, as rclcpp does.
    fn on_use_sim_time(&mut self, on: bool) {
        let clock = &self.receive.clock;
        match (on, self.settings.clock_task.take()) {
            (true, None) => match follow_clock(&mut self.node, clock) {
                Ok(task) => self.settings.clock_task = Some(task),
                Err(e) => tracing::warn!("use_sim_time: /clock not subscribed: {e}"),
            },
            (false, Some(task)) => task.abort(),
            (_, task) => self.settings.clock_task = task,
        }
        clock.set_sim(on);
        tracing::info!(
            "use_sim_time {on}: outputs stamped with {}",
            clock.describe()
        );
    }

    fn on_drift_time_constant(&mut self, tau: Option<f64>) {
        self.receive.driver.set_drift_time_constant(tau);
        tracing::info!(
            "calibration drift tracker {}",
            tau.map_or_else(|| "off".to_string(), |t| format!("on, time constant {t} s"))
        );
    }
}
