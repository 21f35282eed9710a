//! Hot reload of the daemon's models, on SIGHUP (the configured files, read again) and on a
//! change of the `object_model` / `properties_model` parameters (the new file).
//!
//! The new file is loaded and checked away from the hot path (a blocking task for SIGHUP,
//! the parameter service for a parameter change): the same checks as at start (format,
//! layout hash, task, labels) and one forward pass over a frame of zeros that must give
//! finite probabilities. Only then is it handed to the inference thread, which swaps it in
//! between two frames: no frame is lost or delayed by more than the swap of two pointers.
//! On failure the old model keeps serving, the one-line error is logged, counted and shown
//! in `/diagnostics` (`model_reload_failures`, `model_reload_error`), and a parameter change
//! is refused with that error as its reason.
//!
//! A reload keeps the node's tasks: a node started with only an object model cannot gain a
//! properties model at run time (its output topics are fixed at start).

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};

use ros2_client::parameters::ParameterValue;
use tactile_layout::Layout;
use tactile_msgs::diagnostic_msgs::msg::{DiagnosticArray, KeyValue};

use crate::config::NodeConfig;
use tactile_model::Models;

/// The parameters that name model files (changeable at run time).
pub const MODEL_PARAMETERS: [&str; 2] = ["object_model", "properties_model"];

/// What the diagnostics show about the models in use.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReloadStatus {
    pub object_model: Option<PathBuf>,
    pub properties_model: Option<PathBuf>,
    /// `<stem>@<sha256 prefix>` of the models the inference thread will use from the next
    /// frame on.
    pub object_id: String,
    pub properties_id: String,
    pub reloads: u64,
    pub failures: u64,
    /// The last failure, one line; empty when none.
    pub last_error: String,
}

/// Shared by the signal handler, the parameter service and the inference thread.
pub struct ModelReload {
    config: NodeConfig,
    layout: Arc<Layout>,
    /// The calibration of the models the node started with, which the driver uses.
    calibration: tactile_driver::CalibrationConfig,
    /// The hand whose taxel response the running driver applies, if any.
    response_hand: Option<String>,
    /// Held while a file is loaded, so that two reloads never interleave.
    loading: Mutex<()>,
    /// Loaded and checked, waiting for the next frame boundary.
    pending: Mutex<Option<Models>>,
    status: Mutex<ReloadStatus>,
    /// Failures not yet shown in a diagnostics message (each is warned about once).
    unreported_failures: Mutex<Vec<String>>,
    /// The values of the model parameters now (as set, not as resolved: empty where the
    /// bundled default was found).
    parameter_values: Mutex<[String; 2]>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn ids(models: &Models) -> (String, String) {
    (
        models
            .object
            .as_ref()
            .map(|m| m.id.clone())
            .unwrap_or_default(),
        models
            .properties
            .as_ref()
            .map(|m| m.id.clone())
            .unwrap_or_default(),
    )
}

impl ModelReload {
    /// For a node that started with `models` (loaded from `config` for `layout`).
    pub fn new(
        config: &NodeConfig,
        layout: Arc<Layout>,
        models: &Models,
        response_hand: Option<String>,
    ) -> Arc<ModelReload> {
        let (object_id, properties_id) = ids(models);
        Arc::new(ModelReload {
            config: config.clone(),
            layout,
            calibration: models.calibration(),
            response_hand,
            loading: Mutex::new(()),
            pending: Mutex::new(None),
            status: Mutex::new(ReloadStatus {
                object_model: models.object.as_ref().map(|m| m.path.clone()),
                properties_model: models.properties.as_ref().map(|m| m.path.clone()),
                object_id,
                properties_id,
                ..ReloadStatus::default()
            }),
            unreported_failures: Mutex::new(Vec::new()),
            parameter_values: Mutex::new(MODEL_PARAMETERS.map(|name| {
                config
                    .parameters()
                    .into_iter()
                    .find(|(k, _)| *k == name)
                    .and_then(|(_, v)| match v {
                        ParameterValue::String(s) => Some(s),
                        _ => None,
                    })
                    .unwrap_or_default()
            })),
        })
    }

    pub fn status(&self) -> ReloadStatus {
        lock(&self.status).clone()
    }

    /// SIGHUP: loads the model files in use again (someone replaced them on disk).
    pub fn reload_files(&self) -> Result<(), String> {
        let s = self.status();
        self.load(s.object_model, s.properties_model, "SIGHUP")
    }

    /// Loads and checks the given files (the node's tasks must stay the same) and queues
    /// them for the inference thread. On failure nothing changes but the error counters.
    pub fn load(
        &self,
        object: Option<PathBuf>,
        properties: Option<PathBuf>,
        cause: &str,
    ) -> Result<(), String> {
        let _one_at_a_time = lock(&self.loading);
        let result = self.load_checked(object.clone(), properties.clone());
        let mut s = lock(&self.status);
        match result {
            Ok(models) => {
                let (object_id, properties_id) = ids(&models);
                tracing::info!(cause, object = %object_id, properties = %properties_id, "models reloaded");
                s.object_model = object;
                s.properties_model = properties;
                s.object_id = object_id;
                s.properties_id = properties_id;
                s.reloads += 1;
                *lock(&self.pending) = Some(models);
                Ok(())
            }
            Err(e) => {
                let e = format!("model reload ({cause}) refused, the old model keeps serving: {e}");
                tracing::warn!("{e}");
                s.failures += 1;
                s.last_error = e.clone();
                lock(&self.unreported_failures).push(e.clone());
                Err(e)
            }
        }
    }

    fn load_checked(
        &self,
        object: Option<PathBuf>,
        properties: Option<PathBuf>,
    ) -> Result<Models, String> {
        let now = self.status();
        if object.is_some() != now.object_model.is_some()
            || properties.is_some() != now.properties_model.is_some()
        {
            return Err(
                "a reload cannot add or remove a model (the output topics are fixed at start)"
                    .into(),
            );
        }
        let config = NodeConfig {
            object_model: object,
            properties_model: properties,
            ..self.config.clone()
        };
        let models = config
            .load_models(&self.layout)
            .map_err(|e| e.to_string())?;
        // The driver keeps calibrating as it started: a model trained on other frames is
        // refused (a restart with the new models changes the calibration).
        if models.calibration().recorded() != self.calibration.recorded() {
            return Err(format!(
                "calibration mismatch: the new models were trained on frames calibrated {}, the running driver calibrates {}",
                models.calibration().describe(),
                self.calibration.recorded().describe()
            ));
        }
        models
            .check_taxel_response(self.response_hand.as_deref(), "the running driver")
            .map_err(|e| e.to_string())?;
        let zeros = vec![0.0f32; self.layout.len()];
        let (obj, props) = models
            .predict(&zeros)
            .map_err(|e| format!("trial forward pass failed: {e}"))?;
        for p in obj.iter().chain(props.iter()) {
            if p.iter().any(|v| !v.is_finite()) {
                return Err("trial forward pass gave a non-finite probability".into());
            }
        }
        Ok(models)
    }

    /// The parameter validator's answer for a model parameter (`None` for any other):
    /// the current file is accepted as is; another one is loaded, and the set is refused
    /// with the error if it does not load.
    pub fn validate_parameter(
        &self,
        name: &str,
        value: &ParameterValue,
    ) -> Option<Result<(), String>> {
        if !MODEL_PARAMETERS.contains(&name) {
            return None;
        }
        let ParameterValue::String(v) = value else {
            return Some(Err(format!("{name}: a file path (string) is expected")));
        };
        let slot = usize::from(name == "properties_model");
        if lock(&self.parameter_values)[slot] == *v {
            return Some(Ok(()));
        }
        if v.is_empty() {
            return Some(Err(format!(
                "{name}: a model cannot be removed at run time (the output topics are fixed at start)"
            )));
        }
        let now = self.status();
        let asked = Some(PathBuf::from(v));
        let (object, properties) = if slot == 0 {
            (asked, now.properties_model)
        } else {
            (now.object_model, asked)
        };
        let result = self.load(object, properties, &format!("parameter {name}"));
        if result.is_ok() {
            lock(&self.parameter_values)[slot] = v.clone();
        }
        Some(result)
    }

    /// The inference thread, between two frames: the new models, if a reload is waiting.
    pub fn take(&self) -> Option<Models> {
        lock(&self.pending).take()
    }

    /// Adds the reload state to a diagnostics message: `model_reloads`,
    /// `model_reload_failures`, `model_reload_error`, and the model ids in use; a failure
    /// since the last message raises the level to WARN.
    pub fn annotate(&self, msg: &mut DiagnosticArray) {
        let s = self.status();
        let Some(status) = msg.status.first_mut() else {
            return;
        };
        for kv in &mut status.values {
            match kv.key.as_str() {
                "object_model" => kv.value = s.object_id.clone(),
                "properties_model" => kv.value = s.properties_id.clone(),
                _ => {}
            }
        }
        for (k, v) in [
            ("model_reloads", s.reloads.to_string()),
            ("model_reload_failures", s.failures.to_string()),
            ("model_reload_error", s.last_error.clone()),
        ] {
            status.values.push(KeyValue {
                key: k.into(),
                value: v,
            });
        }
        for e in lock(&self.unreported_failures).drain(..) {
            crate::health::warn(msg, &e);
        }
    }
}
