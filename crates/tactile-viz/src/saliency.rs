//! Grad-CAM++ and guided Grad-CAM++ for the last convolution layer (section IV-C, Fig. 8 of
//! Funabashi et al.; Chattopadhay et al., "Grad-CAM++", WACV 2018).
//!
//! For class `c` with score (logit) `S`, feature map `k` of the last convolution layer with
//! activations `A^k_ij` and gradients `g^k_ij = dS / dA^k_ij` (exponential score, so the
//! second and third derivatives are powers of `g`):
//!
//! ```text
//! alpha^k_ij = g^2 / (2 g^2 + sum_ab A^k_ab g^3)        (0 where the denominator is 0)
//! w^k        = sum_ij alpha^k_ij ReLU(g^k_ij)
//! L_ij       = ReLU(sum_k w^k A^k_ij)                   (equation (6))
//! ```
//!
//! In an MS-CNN every region (patch, finger or hand) of a layer has its own filters, so a
//! feature map is one channel of one region and `ij` runs over that region's output cells.
//! `L` lives on the last layer's regions; it is put onto the hand map through the receptive
//! fields of the plan (each output cell covers the input taxels its filters reach through
//! the layers below): a taxel gets the mean of `L` over the output cells that cover it, then
//! the map is scaled to 0..1. That is this network's analogue of Grad-CAM's upsampling.
//!
//! Guided Grad-CAM++ is guided backpropagation (the gradient of `S` with respect to the
//! input frame, with every ReLU passing back only positive gradients where its input was
//! positive) times the Grad-CAM++ map, per taxel and axis, scaled to -1..1.

use candle_core::{CpuStorage, CustomOp1, DType, Layout as TensorLayout, Shape, Tensor, Var};
use tactile_model::{Level, Model, MsCnn, Output, Plan};

use crate::{Result, VizError};

/// The saliency of one frame for one class.
#[derive(Debug, Clone, PartialEq)]
pub struct Saliency {
    /// The explained output (class or property label index) and its label.
    pub class: usize,
    pub label: String,
    /// Its probability (softmax for objects, sigmoid for properties).
    pub probability: f32,
    /// The output the model ranks first, and its probability.
    pub predicted: usize,
    pub predicted_probability: f32,
    /// Grad-CAM++ per hand-map plane cell (`row * cols + col`), 0..1; 0 for padding.
    pub cam: Vec<f32>,
    /// Guided Grad-CAM++ per plane cell and axis, -1..1.
    pub guided: Vec<[f32; 3]>,
    /// The map on the last layer's regions before projection: `(region name, out_h, out_w,
    /// values)`.
    pub last_layer: Vec<(String, usize, usize, Vec<f32>)>,
    /// The last layer's level and index (3 for the nine architectures).
    pub layer_level: Level,
    pub layer_index: usize,
}

impl Saliency {
    /// Where the map is: a short description for titles.
    pub fn layer_name(&self) -> String {
        format!("conv{} ({})", self.layer_index, self.layer_level)
    }
}

/// ReLU whose backward pass lets only positive gradients through, and only where the input
/// was positive (guided backpropagation, Springenberg et al. 2015). CPU, F32.
struct GuidedRelu;

impl CustomOp1 for GuidedRelu {
    fn name(&self) -> &'static str {
        "guided-relu"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &TensorLayout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(values) = storage else {
            candle_core::bail!("guided-relu takes F32");
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("guided-relu takes contiguous tensors");
        };
        let out: Vec<f32> = values[start..end].iter().map(|v| v.max(0.0)).collect();
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let open = arg.gt(0f32)?.to_dtype(DType::F32)?;
        Ok(Some(grad_res.relu()?.mul(&open)?))
    }
}

fn guided_relu(t: &Tensor) -> candle_core::Result<Tensor> {
    t.contiguous()?.apply_op1(GuidedRelu)
}

fn relu(t: &Tensor) -> candle_core::Result<Tensor> {
    t.relu()
}

/// For each output cell `(region, cell)` of the last conv layer, the hand-map plane cells in
/// its receptive field, sorted.
pub fn receptive_fields(plan: &Plan) -> Vec<Vec<Vec<u32>>> {
    // fields[region][cell] of the layer below; starts at the input patches.
    let mut below: Vec<Vec<Vec<u32>>> = plan
        .input
        .iter()
        .map(|p| {
            let mut cells = Vec::with_capacity(p.rows * p.cols);
            for y in 0..p.rows {
                for x in 0..p.cols {
                    cells.push(vec![((p.row + y) * plan.map_cols + p.col + x) as u32]);
                }
            }
            cells
        })
        .collect();
    let mut below_w: Vec<usize> = plan.input.iter().map(|p| p.cols).collect();
    for c in &plan.convs {
        let mut fields = Vec::with_capacity(c.regions.len());
        for r in &c.regions {
            let mut region = Vec::with_capacity(r.out_h * r.out_w);
            for oy in 0..r.out_h {
                for ox in 0..r.out_w {
                    let mut f: Vec<u32> = Vec::new();
                    for ky in 0..r.fh {
                        for kx in 0..r.fw {
                            if let Some((src, y, x)) = r.cells[(oy + ky) * r.in_w + ox + kx] {
                                let src = src as usize;
                                let i = y as usize * below_w[src] + x as usize;
                                f.extend_from_slice(&below[src][i]);
                            }
                        }
                    }
                    f.sort_unstable();
                    f.dedup();
                    region.push(f);
                }
            }
            fields.push(region);
        }
        below_w = c.regions.iter().map(|r| r.out_w).collect();
        below = fields;
    }
    below
}

/// Grad-CAM++ and guided Grad-CAM++ of `model` for one `frame`; `class` is the output to
/// explain (the model's top output when `None`).
pub fn grad_cam_pp(model: &Model, frame: &[f32], class: Option<usize>) -> Result<Saliency> {
    let plan = model.plan();
    check_inputs(model, frame, class)?;
    let net = model.net();
    let x = Tensor::from_slice(frame, (1, frame.len()), model.device())?;

    // Grad-CAM++: gradients of the class score at the last conv layer's activations.
    let acts = net.last_conv_activations(&x, &relu)?.detach();
    let a = Var::from_tensor(&acts)?;
    let logits = net.logits_from_last_conv(a.as_tensor(), &x, &relu)?;
    let mut probs = logits.flatten_all()?.to_vec1::<f32>()?;
    Output::of(model.task(), &plan.config).apply(&mut probs);
    let predicted = probs
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let class = class.unwrap_or(predicted);
    let score = logits.narrow(1, class, 1)?.sum_all()?;
    let grads = score.backward()?;
    let g = match grads.get(a.as_tensor()) {
        Some(g) => g.clone(),
        None => acts.zeros_like()?,
    };
    let last = plan.convs.last().ok_or_else(|| VizError::Input {
        what: "model".into(),
        reason: "the network has no convolution layer".into(),
    })?;
    let (map, cells) = region_map(&acts, &g)?;
    let cam = onto_hand_map(plan, &map, cells);
    let guided = guided_map(net, &x, class, plan, &cam)?;

    let last_layer = last
        .regions
        .iter()
        .enumerate()
        .map(|(r, reg)| {
            (
                reg.name.clone(),
                reg.out_h,
                reg.out_w,
                map[r * cells..(r + 1) * cells].to_vec(),
            )
        })
        .collect();
    Ok(Saliency {
        class,
        label: model.labels()[class].clone(),
        probability: probs[class],
        predicted,
        predicted_probability: probs[predicted],
        cam,
        guided,
        last_layer,
        layer_level: last.level,
        layer_index: last.index,
    })
}

/// A frame of the model's length and a class among its outputs.
fn check_inputs(model: &Model, frame: &[f32], class: Option<usize>) -> Result<()> {
    let outputs = model.labels().len();
    if frame.len() != model.frame_len() {
        return Err(VizError::Input {
            what: "frame".into(),
            reason: format!(
                "{} values, the model takes {}",
                frame.len(),
                model.frame_len()
            ),
        });
    }
    if let Some(c) = class {
        if c >= outputs {
            return Err(VizError::Input {
                what: "class".into(),
                reason: format!("{c} is out of range: the model has {outputs} outputs"),
            });
        }
    }
    Ok(())
}

/// The Grad-CAM++ map `L` on the last layer's regions from its activations `acts` and their
/// gradients `g` (both regions x cells x channels), `region * cells + cell`; and the cells
/// per region.
fn region_map(acts: &Tensor, g: &Tensor) -> Result<(Vec<f32>, usize)> {
    let (regions, cells, channels) = acts.dims3()?;
    let av = acts.flatten_all()?.to_vec1::<f32>()?;
    let gv = g.flatten_all()?.to_vec1::<f32>()?;
    let at = |r: usize, i: usize, k: usize| (r * cells + i) * channels + k;
    let mut map = vec![0f32; regions * cells];
    for r in 0..regions {
        let mut weights = vec![0f32; channels];
        for (k, w) in weights.iter_mut().enumerate() {
            let sum_a: f32 = (0..cells).map(|i| av[at(r, i, k)]).sum();
            for i in 0..cells {
                let gi = gv[at(r, i, k)];
                let g2 = gi * gi;
                let denom = 2.0 * g2 + sum_a * g2 * gi;
                let alpha = if denom != 0.0 { g2 / denom } else { 0.0 };
                *w += alpha * gi.max(0.0);
            }
        }
        for i in 0..cells {
            let l: f32 = (0..channels).map(|k| weights[k] * av[at(r, i, k)]).sum();
            map[r * cells + i] = l.max(0.0);
        }
    }
    Ok((map, cells))
}

/// `map` (on the last layer's regions, `cells` each) put onto the hand map through the
/// receptive fields: each plane cell gets the mean over the output cells covering it,
/// scaled to 0..1.
fn onto_hand_map(plan: &Plan, map: &[f32], cells: usize) -> Vec<f32> {
    let fields = receptive_fields(plan);
    let plane = plan.plane_len;
    let mut sum = vec![0f32; plane];
    let mut count = vec![0u32; plane];
    for (r, region) in fields.iter().enumerate() {
        for (i, field) in region.iter().enumerate() {
            let v = map.get(r * cells + i).copied().unwrap_or(0.0);
            for &p in field {
                sum[p as usize] += v;
                count[p as usize] += 1;
            }
        }
    }
    let mut cam: Vec<f32> = sum
        .iter()
        .zip(&count)
        .map(|(&s, &n)| if n > 0 { s / n as f32 } else { 0.0 })
        .collect();
    let peak = cam.iter().copied().fold(0f32, f32::max);
    if peak > 0.0 {
        cam.iter_mut().for_each(|v| *v /= peak);
    }
    cam
}

/// Guided backpropagation of `class`'s score to the input `x`, times the map `cam`, per
/// plane cell and axis, scaled to -1..1.
fn guided_map(
    net: &MsCnn,
    x: &Tensor,
    class: usize,
    plan: &Plan,
    cam: &[f32],
) -> Result<Vec<[f32; 3]>> {
    let xv = Var::from_tensor(x)?;
    let gacts = net.last_conv_activations(xv.as_tensor(), &guided_relu)?;
    let glogits = net.logits_from_last_conv(&gacts, xv.as_tensor(), &guided_relu)?;
    let ggrads = glogits.narrow(1, class, 1)?.sum_all()?.backward()?;
    let gx = match ggrads.get(xv.as_tensor()) {
        Some(g) => g.flatten_all()?.to_vec1::<f32>()?,
        None => vec![0.0; x.elem_count()],
    };
    let plane = plan.plane_len;
    let axes = plan.map_channels.min(3);
    let mut guided = vec![[0f32; 3]; plane];
    for (cell, out) in guided.iter_mut().enumerate() {
        for (ch, o) in out.iter_mut().enumerate().take(axes) {
            *o = gx[ch * plane + cell] * cam[cell];
        }
    }
    scale_guided(&mut guided);
    Ok(guided)
}

/// Scales `guided` by the 98th percentile of |value| (clamped above), so one extreme taxel
/// does not leave the rest grey.
fn scale_guided(guided: &mut [[f32; 3]]) {
    let mut mags: Vec<f32> = guided
        .iter()
        .flat_map(|v| v.iter())
        .map(|v| v.abs())
        .collect();
    mags.sort_by(f32::total_cmp);
    let gpeak = mags
        .get(mags.len().saturating_sub(1) * 98 / 100)
        .copied()
        .filter(|&p| p > 0.0)
        .or_else(|| mags.last().copied())
        .unwrap_or(0.0);
    if gpeak > 0.0 {
        guided.iter_mut().for_each(|v| {
            v.iter_mut()
                .for_each(|x| *x = (*x / gpeak).clamp(-1.0, 1.0))
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use tactile_layout::Layout;
    use tactile_model::{Arch, NetConfig, Task};

    fn labels(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("object{i}")).collect()
    }

    #[test]
    fn receptive_fields_cover_every_taxel_in_all_nine() {
        let layout = Layout::default_layout().unwrap();
        let taxels: Vec<u32> = layout
            .patches()
            .iter()
            .flat_map(|p| p.taxel_cells.iter().map(|&c| c as u32))
            .collect();
        for arch in Arch::ALL {
            let plan = Plan::generate(&NetConfig::new(arch, 4), &layout).unwrap();
            let fields = receptive_fields(&plan);
            assert_eq!(fields.len(), plan.convs[2].regions.len(), "{arch}");
            let covered: std::collections::BTreeSet<u32> =
                fields.iter().flatten().flatten().copied().collect();
            for t in &taxels {
                assert!(covered.contains(t), "{arch}: taxel cell {t} not covered");
            }
        }
        // Architecture VI's last layer is one 1x1 output per patch: its field is the patch.
        let plan = Plan::generate(&NetConfig::new(Arch::VI, 4), &layout).unwrap();
        let fields = receptive_fields(&plan);
        let tip = &layout.patches()[0];
        assert_eq!(fields[0].len(), 1);
        assert_eq!(fields[0][0].len(), (tip.rows * tip.cols) as usize);
    }

    #[test]
    fn saliency_of_a_random_network_in_all_nine_architectures() {
        let layout = Layout::default_layout().unwrap();
        let dev = Device::Cpu;
        let frame: Vec<f32> = (0..layout.len())
            .map(|i| 0.3 + 0.2 * ((i * 7919) % 97) as f32 / 97.0)
            .collect();
        for arch in Arch::ALL {
            let model = Model::new_random(
                &layout,
                NetConfig::new(arch, 4),
                Task::Object,
                labels(4),
                5,
                &dev,
            )
            .unwrap();
            let s = grad_cam_pp(&model, &frame, None).unwrap();
            assert_eq!(s.cam.len(), layout.plane_len());
            assert!(s.cam.iter().all(|v| (0.0..=1.0).contains(v)), "{arch}");
            assert!(
                s.guided.iter().flatten().all(|v| (-1.0..=1.0).contains(v)),
                "{arch}"
            );
            assert_eq!(s.layer_index, 3);
            assert_eq!(s.predicted, s.class);
            let probs = model.predict(&frame).unwrap();
            assert!((probs[s.class] - s.probability).abs() < 1e-5, "{arch}");
            let s2 = grad_cam_pp(&model, &frame, Some(3)).unwrap();
            assert_eq!((s2.class, s2.label.as_str()), (3, "object3"));
        }
    }

    /// A class score that depends on one patch only: Grad-CAM++ must put the map there.
    #[test]
    fn the_map_lands_where_the_score_comes_from() {
        let layout = Layout::default_layout().unwrap();
        let dev = Device::Cpu;
        let model = Model::new_random(
            &layout,
            NetConfig::new(Arch::VI, 2),
            Task::Object,
            labels(2),
            7,
            &dev,
        )
        .unwrap();
        // Rebuild the model with FC1 reading only the features of patch 5 (little.tip in
        // the default layout's plan order, or whichever is region 5).
        let plan = model.plan().clone();
        let mut tensors = model.tensors().clone();
        let w = tensors["fc1.weight"].to_vec2::<f32>().unwrap();
        let per_region = plan.convs[2].out_cells() * plan.convs[2].out_channels;
        let keep = 5 * per_region..6 * per_region;
        let masked: Vec<f32> = w
            .iter()
            .flat_map(|row| {
                row.iter()
                    .enumerate()
                    .map(|(j, &v)| if keep.contains(&j) { v.abs() } else { 0.0 })
                    .collect::<Vec<_>>()
            })
            .collect();
        let shape = tensors["fc1.weight"].dims().to_vec();
        tensors.insert(
            "fc1.weight".into(),
            Tensor::from_vec(masked, shape.as_slice(), &dev).unwrap(),
        );
        let model = Model::from_tensors(model.info.clone(), plan.clone(), tensors, &dev).unwrap();
        let frame: Vec<f32> = (0..layout.len())
            .map(|i| 0.5 + 0.4 * ((i * 31) % 17) as f32 / 17.0)
            .collect();
        let s = grad_cam_pp(&model, &frame, Some(0)).unwrap();
        let region = &plan.convs[2].regions[5].name;
        let p = layout.patches().iter().find(|p| &p.name == region).unwrap();
        let inside: f32 = p.taxel_cells.iter().map(|&c| s.cam[c as usize]).sum();
        let outside: f32 = layout
            .patches()
            .iter()
            .filter(|q| q.name != p.name)
            .flat_map(|q| q.taxel_cells.iter())
            .map(|&c| s.cam[c as usize])
            .sum();
        assert!(inside > 0.0, "no saliency on {region}");
        assert_eq!(outside, 0.0, "saliency outside {region}");
    }

    #[test]
    fn bad_frames_and_classes_are_errors() {
        let layout = Layout::default_layout().unwrap();
        let model = Model::new_random(
            &layout,
            NetConfig::new(Arch::IV, 3),
            Task::Object,
            labels(3),
            1,
            &Device::Cpu,
        )
        .unwrap();
        assert!(grad_cam_pp(&model, &[0.0; 10], None).is_err());
        assert!(grad_cam_pp(&model, &vec![0.0; layout.len()], Some(3)).is_err());
    }
}
