//! Setting the node up: the layout, models and driver, the ROS node with its services,
//! publishers and subscriptions, and the inference thread, all held by one [`Daemon`] that
//! the event loop runs and [`Daemon::shutdown`] takes apart.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ros2_client::parameters::ParameterValue;
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, Publisher, Subscription};
use tactile_driver::wire::{Decoded, JointStateView, SensStreamView};
use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_layout::Layout;
use tactile_model::{Models, Predictions};
use tactile_msgs::diagnostic_msgs::msg::DiagnosticArray;
use tactile_msgs::tactile_msgs::msg::{HandFrame as HandFrameMsg, TactileInference};
use tactile_msgs::vision_msgs::msg::Classification;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use super::diagnostics::{diagnostics_period, Diagnostics, DiagnosticsNames};
use super::inference::{self, lock, Inference, InferenceStats, Outputs};
use super::messages::OutMessages;
use super::queue::FrameQueue;
use super::{
    NodeReport, NodeStatus, DIAGNOSTICS_TOPIC, HAND_FRAME_TOPIC, INFERENCE_TOPIC, OBJECT_TOPIC,
    PROPERTIES_TOPIC,
};
use crate::clock::RosClock;
use crate::config::NodeConfig;
use crate::dds;
use crate::reload::ModelReload;
use crate::security::PeerAuthentication;
use crate::tare::{Tare, TriggerRequest, TriggerResponse};
use crate::{Result, RosError};

/// The `~/tare` server.
pub(crate) type TareServer = ros2_client::Server<TriggerRequest, TriggerResponse>;

/// The topics the node reads and writes, resolved (namespace, remaps).
pub(crate) struct Topics {
    pub(crate) tactile: String,
    pub(crate) joint: String,
    pub(crate) object: String,
    pub(crate) inference: String,
    pub(crate) tare_service: String,
}

/// The two inputs: subscriptions of the node (so the graph lists them), each sample read by
/// a serde seed straight into the driver's reused view of its message.
pub(crate) struct Inputs {
    pub(crate) tactile: Subscription<Decoded>,
    pub(crate) joint: Subscription<Decoded>,
    pub(crate) tactile_view: Arc<Mutex<SensStreamView>>,
    pub(crate) joint_view: Arc<Mutex<JointStateView>>,
    pub(crate) limits: tactile_msgs::cdr::Limits,
}

/// What the receive task works on, message by message.
pub(crate) struct Receive {
    pub(crate) driver: Driver,
    /// The frame the driver writes into, reused.
    pub(crate) frame: HandFrame,
    pub(crate) tare: Tare,
    pub(crate) queue: Arc<FrameQueue>,
    pub(crate) clock: Arc<RosClock>,
    pub(crate) read_errors: u64,
}

/// The run-time parameter sets that reach the receive task, and the `/clock` reader they
/// make or drop.
pub(crate) struct Settings {
    pub(crate) use_sim_time: watch::Receiver<bool>,
    pub(crate) drift_time_constant: watch::Receiver<Option<f64>>,
    /// The `/clock` reader, while `use_sim_time` is true (as rclcpp: none otherwise).
    pub(crate) clock_task: Option<JoinHandle<()>>,
}

/// What the periodic `/diagnostics` are made of.
pub(crate) struct Reports {
    pub(crate) diagnostics: Diagnostics,
    pub(crate) health: crate::health::HealthDiagnostics,
    pub(crate) publisher: Publisher<DiagnosticArray>,
    pub(crate) period: Duration,
    pub(crate) reload: Arc<ModelReload>,
    pub(crate) inference: Arc<Mutex<InferenceStats>>,
}

/// What the receive task reads from: the input subscriptions and the `~/tare` server.
pub(crate) struct Endpoints {
    pub(crate) inputs: Inputs,
    pub(crate) tare_server: TareServer,
}

/// What the receive task's event handlers work on.
pub(crate) struct ReceiveTask {
    pub(crate) status: Arc<NodeStatus>,
    pub(crate) topics: Topics,
    pub(crate) receive: Receive,
    pub(crate) settings: Settings,
    pub(crate) reports: Reports,
    pub(crate) node: ros2_client::Node,
}

/// A running node: everything [`Daemon::setup`] made.
pub(crate) struct Daemon {
    pub(crate) endpoints: Endpoints,
    pub(crate) task: ReceiveTask,
    worker: std::thread::JoinHandle<()>,
    /// The parameter services and the `/rosout` publisher.
    background: Vec<JoinHandle<()>>,
    ctx: ros2_client::Context,
}

/// The sending halves of the run-time parameter sets, for the parameter services.
struct SettingSenders {
    use_sim_time: watch::Sender<bool>,
    drift_time_constant: watch::Sender<Option<f64>>,
}

impl Daemon {
    /// Loads the layout and the models, joins the graph and starts the inference thread.
    pub(crate) fn setup(config: NodeConfig, status: Arc<NodeStatus>) -> Result<Daemon> {
        let layout = Arc::new(Layout::load(&config.layout)?);
        let preset = layout.preset(&config.preset)?.clone();
        let models = config.load_models(&layout)?;
        let driver = Driver::new(layout.clone(), &preset, driver_config(&config, &models)?)?;
        let response_hand = driver.calibration().response_hand().map(str::to_string);
        models.check_taxel_response(
            response_hand.as_deref(),
            "the driver (parameter taxel_response)",
        )?;
        let reload = ModelReload::new(&config, layout.clone(), &models, response_hand);
        let (sim_tx, sim_rx) = watch::channel(config.use_sim_time);
        let (drift_tx, drift_rx) =
            watch::channel(driver.config().calibration.drift_time_constant_s);

        let (ctx, security) = dds::context(&config.dds)?;
        let mut node = ros_node(&ctx, &config)?;
        let clock = Arc::new(RosClock::new(config.use_sim_time));
        let clock_task = if config.use_sim_time {
            Some(follow_clock(&mut node, &clock)?)
        } else {
            None
        };
        let mut background = Vec::new();
        let peers = Arc::new(PeerAuthentication::default());
        if security.is_enabled() {
            background.push(peers.watch(&ctx.domain_participant()));
        }
        background.extend(rosout(&ctx, &mut node, &config, &clock)?);
        let senders = SettingSenders {
            use_sim_time: sim_tx,
            drift_time_constant: drift_tx,
        };
        background.push(parameter_services(
            &mut node, &config, &reload, &clock, senders,
        )?);
        let (tare_server, tare_service) = tare_server(&mut node, &config)?;
        let topics = Topics {
            tactile: input_topic(&config, &config.tactile_topic, &preset.tactile_topic),
            joint: input_topic(&config, &config.joint_topic, &preset.joint_topic),
            object: config.topic(OBJECT_TOPIC),
            inference: config.topic(INFERENCE_TOPIC),
            tare_service,
        };
        let outputs = outputs(&mut node, &config, &layout, &models)?;
        let publisher = typed_publisher(
            &mut node,
            &config.topic(DIAGNOSTICS_TOPIC),
            DiagnosticArray::TYPE,
        )?;
        let inputs = inputs(&mut node, &config, &topics, &driver)?;
        let names = diagnostics_names(&node, &layout, &topics, &models);

        let queue = Arc::new(FrameQueue::new(config.queue_depth));
        let stats = Arc::new(Mutex::new(InferenceStats::default()));
        let inference = Inference {
            messages: OutMessages::new(&models, &config.frame_id, layout.name(), layout.hash()),
            models,
            reload: reload.clone(),
            outputs,
            predictions: Predictions::default(),
            layout_name: layout.name().to_string(),
            layout_hash: layout.hash().to_string(),
            frame_id: config.frame_id.clone(),
            stats: stats.clone(),
            status: status.clone(),
        };
        let worker = inference::spawn(inference, queue.clone(), config.inference_priority)?;
        tracing::info!(
            node = %node.fully_qualified_name(),
            tactile = %topics.tactile,
            joints = %topics.joint,
            domain = ctx.domain_id(),
            "tactile node running"
        );
        let reports = Reports {
            diagnostics: Diagnostics::new(
                names,
                &layout,
                &config,
                clock.clone(),
                (security, peers),
            )?,
            health: crate::health::HealthDiagnostics::new(
                layout.patches().iter().map(|p| p.name.clone()).collect(),
                topics.joint.clone(),
                driver.config().max_joint_age_ns,
            ),
            publisher,
            period: diagnostics_period(config.diagnostics_period_s)?,
            reload,
            inference: stats,
        };
        let receive = Receive {
            tare: Tare::new(&driver, topics.tare_service.clone()),
            frame: HandFrame::zeros(&layout),
            driver,
            queue,
            clock,
            read_errors: 0,
        };
        Ok(Daemon {
            endpoints: Endpoints {
                inputs,
                tare_server,
            },
            task: ReceiveTask {
                status,
                topics,
                receive,
                settings: Settings {
                    use_sim_time: sim_rx,
                    drift_time_constant: drift_rx,
                    clock_task,
                },
                reports,
                node,
            },
            worker,
            background,
            ctx,
        })
    }

    /// Stops the inference thread once it has drained the queue, leaves the graph
    /// (readers, writers, then the node and the participant) and gives the totals.
    pub(crate) async fn shutdown(self) -> NodeReport {
        let Daemon {
            endpoints,
            task,
            worker,
            mut background,
            ctx,
        } = self;
        let ReceiveTask {
            status,
            receive,
            settings,
            reports,
            node,
            ..
        } = task;
        receive.queue.close();
        let _ = tokio::task::spawn_blocking(move || worker.join()).await;
        let report = node_report(&receive, &status, &reports.inference);
        drop(endpoints);
        drop(reports);
        background.extend(settings.clock_task);
        for task in &background {
            task.abort();
        }
        for task in background {
            let _ = tokio::time::timeout(Duration::from_secs(2), task).await;
        }
        drop(node);
        drop(ctx);
        tracing::info!("tactile node stopped");
        report
    }
}

/// The node's totals from the driver's, the queue's and the inference thread's counts.
fn node_report(
    receive: &Receive,
    status: &NodeStatus,
    inference: &Mutex<InferenceStats>,
) -> NodeReport {
    let stats = receive.driver.stats();
    let mut dropped: BTreeMap<String, u64> = stats
        .dropped()
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    let queue_dropped = receive.queue.dropped();
    if queue_dropped > 0 {
        dropped.insert("queue_full".into(), queue_dropped);
    }
    NodeReport {
        tactile_messages: stats.tactile_messages,
        joint_messages: stats.joint_messages,
        frames: stats.frames,
        published: status.published.load(Ordering::SeqCst),
        dropped,
        rejected: stats
            .rejected()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        latency: lock(inference).latencies.total(),
    }
}

/// The driver as configured, calibrating as the models' training frames were.
fn driver_config(config: &NodeConfig, models: &Models) -> Result<DriverConfig> {
    let tau = config.calibration_drift_tau_s;
    Ok(DriverConfig {
        max_joint_age_ns: (config.max_joint_age_ms.max(0.0) * 1e6) as u64,
        missing_patch: config.missing_patch,
        unknown_joints: config.unknown_joints,
        calibration: tactile_driver::CalibrationConfig {
            // A run-time choice, not the model's: the frames stay calibrated as trained.
            drift_time_constant_s: crate::config::drift_tau(tau).map_err(|reason| {
                RosError::parameter(crate::config::DRIFT_TAU_PARAMETER, tau, reason)
            })?,
            ..models.calibration()
        },
        response: config
            .taxel_response
            .as_deref()
            .map(|path| {
                tactile_core::TaxelResponse::load(path)
                    .map(std::sync::Arc::new)
                    .map_err(|e| {
                        RosError::parameter("taxel_response", path.display(), e.to_string())
                    })
            })
            .transpose()?,
        ..DriverConfig::default()
    })
}

/// An input topic: as configured, else the preset's.
fn input_topic(config: &NodeConfig, configured: &str, preset: &str) -> String {
    config.topic(if configured.is_empty() {
        preset
    } else {
        configured
    })
}

/// The ROS node. No ros2-client `Spinner`: it would subscribe `/clock` as
/// builtin_interfaces/msg/Time (a second type on the topic) and describe no parameter. The
/// node serves its parameters ([`crate::params`]), follows `/clock` ([`crate::clock`]) and
/// logs on `/rosout` ([`crate::rosout`]) itself, through ros2-client's public API.
fn ros_node(ctx: &ros2_client::Context, config: &NodeConfig) -> Result<ros2_client::Node> {
    let options = NodeOptions::new()
        .enable_rosout(false)
        .start_parameter_services(false);
    let node_name =
        NodeName::new(&dds::absolute(&config.namespace), &config.node_name).map_err(|e| {
            RosError::Name {
                name: format!("{}/{}", config.namespace, config.node_name),
                reason: format!("{e:?}"),
            }
        })?;
    ctx.new_node(node_name, options)
        .map_err(|e| RosError::dds("node", format!("{e:?}")))
}

/// A `/clock` reader feeding `clock`.
pub(crate) fn follow_clock(
    node: &mut ros2_client::Node,
    clock: &Arc<RosClock>,
) -> Result<JoinHandle<()>> {
    Ok(tokio::spawn(crate::clock::follow(
        crate::clock::subscribe(node)?,
        clock.clone(),
    )))
}

/// The `/rosout` publisher task, when the process logs to `/rosout`.
fn rosout(
    ctx: &ros2_client::Context,
    node: &mut ros2_client::Node,
    config: &NodeConfig,
    clock: &Arc<RosClock>,
) -> Result<Option<JoinHandle<()>>> {
    let Some(records) = crate::rosout::take_receiver() else {
        return Ok(None);
    };
    let publisher = node
        .create_publisher::<ros2_client::log::Log>(
            &ctx.get_rosout_topic(),
            Some(crate::rosout::qos()),
        )
        .map_err(|e| RosError::dds("publisher of /rosout", e))?;
    Ok(Some(tokio::spawn(crate::rosout::publish(
        records,
        publisher,
        crate::rosout::logger_name(&config.namespace, &config.node_name),
        clock.clone(),
    ))))
}

/// The six parameter services. Every parameter is read only except the model files (a new
/// one is loaded, checked and swapped in), the drift tracker's time constant (handed to the
/// driver) and `use_sim_time` (the receive task makes or drops the `/clock` reader).
fn parameter_services(
    node: &mut ros2_client::Node,
    config: &NodeConfig,
    reload: &Arc<ModelReload>,
    clock: &Arc<RosClock>,
    senders: SettingSenders,
) -> Result<JoinHandle<()>> {
    let validate = {
        let reload = reload.clone();
        Box::new(move |name: &str, value: &ParameterValue| {
            if let Some(checked) = reload.validate_parameter(name, value) {
                return checked;
            }
            match (name, value) {
                (crate::config::DRIFT_TAU_PARAMETER, ParameterValue::Double(t)) => {
                    crate::config::drift_tau(*t).map(|_| ())
                }
                _ => Ok(()),
            }
        })
    };
    let apply = Box::new(move |name: &str, value: &ParameterValue| {
        match (name, value) {
            (crate::config::DRIFT_TAU_PARAMETER, ParameterValue::Double(t)) => {
                let tau = crate::config::drift_tau(*t)?;
                // The receive task applies it between two messages.
                senders
                    .drift_time_constant
                    .send_if_modified(|now| std::mem::replace(now, tau) != tau);
            }
            ("use_sim_time", ParameterValue::Boolean(on)) => {
                senders
                    .use_sim_time
                    .send_if_modified(|now| std::mem::replace(now, *on) != *on);
            }
            _ => {}
        }
        Ok(())
    });
    let table = crate::params::ParameterTable::new(config.parameter_table()?, validate, apply);
    let services = crate::params::ParameterServices::create(node, clock.clone())?;
    Ok(tokio::spawn(services.serve(table)))
}

/// `~/tare` (std_srvs/srv/Trigger), answered on the receive task, where the driver is; and
/// the service's resolved name.
fn tare_server(node: &mut ros2_client::Node, config: &NodeConfig) -> Result<(TareServer, String)> {
    let service = config.topic(&format!(
        "{}/{}",
        node.fully_qualified_name(),
        crate::tare::TARE_SERVICE
    ));
    let name = Name::parse(&service).map_err(|e| RosError::Name {
        name: service.clone(),
        reason: format!("{e:?}"),
    })?;
    let (pkg, ty) = crate::tare::TRIGGER_TYPE;
    let server = node
        .create_server::<TriggerRequest, TriggerResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &name,
            &ros2_client::ServiceTypeName::new(pkg, ty),
            service_qos(),
            service_qos(),
        )
        .map_err(|e| RosError::dds(format!("service {service}"), format!("{e:?}")))?;
    Ok((server, service))
}

/// The publishers of a frame's outputs: those of the models loaded, `/tactile/inference`,
/// and the hand frame and hand map when asked for.
fn outputs(
    node: &mut ros2_client::Node,
    config: &NodeConfig,
    layout: &Arc<Layout>,
    models: &Models,
) -> Result<Outputs> {
    let classification = |node: &mut ros2_client::Node, present: bool, topic: &str| {
        present
            .then(|| typed_publisher(node, &config.topic(topic), Classification::TYPE))
            .transpose()
    };
    Ok(Outputs {
        object: classification(node, models.object.is_some(), OBJECT_TOPIC)?,
        properties: classification(node, models.properties.is_some(), PROPERTIES_TOPIC)?,
        inference: typed_publisher(node, &config.topic(INFERENCE_TOPIC), TactileInference::TYPE)?,
        hand_frame: config
            .publish_hand_frame
            .then(|| typed_publisher(node, &config.topic(HAND_FRAME_TOPIC), HandFrameMsg::TYPE))
            .transpose()?,
        hand_map: hand_map(node, config, layout, models)?,
    })
}

/// The hand map publisher, when `hand_map_rate_hz` is not 0.
fn hand_map(
    node: &mut ros2_client::Node,
    config: &NodeConfig,
    layout: &Arc<Layout>,
    models: &Models,
) -> Result<Option<crate::hand_map::HandMap>> {
    if config.hand_map_rate_hz == 0.0 {
        return Ok(None);
    }
    let saliency_model = match (&models.object, config.hand_map_saliency) {
        (Some(m), true) => Some(m.path.as_path()),
        (None, true) => {
            return Err(RosError::parameter(
                "hand_map_saliency",
                true,
                "saliency needs an object model",
            ))
        }
        _ => None,
    };
    let publisher = typed_publisher(
        node,
        &config.topic(crate::hand_map::HAND_MAP_TOPIC),
        tactile_msgs::sensor_msgs::msg::Image::TYPE,
    )?;
    Ok(Some(crate::hand_map::HandMap::start(
        layout.clone(),
        config.hand_map_rate_hz,
        saliency_model,
        publisher,
    )?))
}

/// The tactile and joint subscriptions, with the views their seeds fill.
fn inputs(
    node: &mut ros2_client::Node,
    config: &NodeConfig,
    topics: &Topics,
    driver: &Driver,
) -> Result<Inputs> {
    let qos = dds::qos_profile(config.qos.reliability, config.qos.depth);
    Ok(Inputs {
        tactile: typed_subscription(
            node,
            &topics.tactile,
            tactile_msgs::xela_server_ros2::msg::SensStream::TYPE,
            qos.clone(),
        )?,
        joint: typed_subscription(
            node,
            &topics.joint,
            tactile_msgs::sensor_msgs::msg::JointState::TYPE,
            qos,
        )?,
        tactile_view: Arc::new(Mutex::new(SensStreamView::new())),
        joint_view: Arc::new(Mutex::new(JointStateView::new())),
        limits: driver.config().limits,
    })
}

/// What `/diagnostics` names the node, its hardware, topics and models by.
fn diagnostics_names(
    node: &ros2_client::Node,
    layout: &Layout,
    topics: &Topics,
    models: &Models,
) -> DiagnosticsNames {
    let id = |m: &Option<tactile_model::LoadedModel>| {
        m.as_ref().map(|m| m.id.clone()).unwrap_or_default()
    };
    DiagnosticsNames {
        name: format!(
            "{}: inference",
            node.fully_qualified_name().trim_start_matches('/')
        ),
        hardware_id: layout.name().to_string(),
        tactile_topic: topics.tactile.clone(),
        joint_topic: topics.joint.clone(),
        object_model: id(&models.object),
        properties_model: id(&models.properties),
    }
}

fn out_qos() -> ros2_client::QosProfile {
    dds::qos_profile(dds::Reliability::Reliable, 10)
}

/// Services: reliable, volatile, keep last 10 (ROS `ServicesQoS`).
fn service_qos() -> ros2_client::QosProfile {
    dds::qos_profile(dds::Reliability::Reliable, 10)
}

/// The name and type of `topic` of type `ros_type` (`pkg/msg/Name`).
fn topic_parts(topic: &str, ros_type: &str) -> Result<(Name, MessageTypeName)> {
    let name = Name::parse(topic).map_err(|e| RosError::Name {
        name: topic.to_string(),
        reason: format!("{e:?}"),
    })?;
    let mut parts = ros_type.split('/');
    let (Some(pkg), Some(_), Some(ty)) = (parts.next(), parts.next(), parts.next()) else {
        return Err(RosError::TypeName {
            type_name: ros_type.to_string(),
        });
    };
    Ok((name, MessageTypeName::new(pkg, ty)))
}

/// A subscription of the node (listed in the graph) to `topic` of type `ros_type`.
fn typed_subscription<M: 'static>(
    node: &mut ros2_client::Node,
    topic: &str,
    ros_type: &str,
    qos: ros2_client::QosProfile,
) -> Result<Subscription<M>> {
    let (name, ty) = topic_parts(topic, ros_type)?;
    let t = node
        .create_topic(&name, ty, &qos)
        .map_err(|e| RosError::dds(format!("topic {topic}"), e))?;
    node.create_subscription::<M>(&t, Some(qos))
        .map_err(|e| RosError::dds(format!("subscription of {topic}"), e))
}

/// A publisher of the node to `topic` of type `ros_type`.
fn typed_publisher<M: serde::Serialize>(
    node: &mut ros2_client::Node,
    topic: &str,
    ros_type: &str,
) -> Result<Publisher<M>> {
    let (name, ty) = topic_parts(topic, ros_type)?;
    let t = node
        .create_topic(&name, ty, &out_qos())
        .map_err(|e| RosError::dds(format!("topic {topic}"), e))?;
    node.create_publisher::<M>(&t, Some(out_qos()))
        .map_err(|e| RosError::dds(format!("publisher of {topic}"), e))
}

/// Type names of the generated messages, for typed publishers.
trait RosType {
    const TYPE: &'static str;
}
impl<M: tactile_msgs::RosMessage> RosType for M {
    const TYPE: &'static str = M::TYPE_NAME;
}
