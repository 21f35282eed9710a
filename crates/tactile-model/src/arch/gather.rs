//! What every implementation of a plan's convolutions shares: the im2col gather tables (which
//! input cell each filter tap of each output cell reads) and the packing of a region's
//! filters into the matrix the gathered columns multiply. The candle layer
//! ([`MorphConv`](crate::net::MorphConv)), the batch-1 forward ([`packed`](crate::packed)) and
//! the training step ([`packed_train`](crate::packed_train)) all read them from here.

use super::{ConvPlan, ConvRegion, Plan};
use crate::{ModelError, Result};

/// Gather sentinel: the tap reads zero padding (or is a tap past a region's filter, where
/// a layer's regions are padded to its largest filter).
pub const PAD: u32 = u32::MAX;

impl Plan {
    /// Cells of the input of conv layer `layer` (0-based): conv1 reads the hand-map plane
    /// (cell `row * map_cols + col`), a later layer the previous layer's outputs,
    /// region-major (cell `region * out_cells + row * out_w + col`).
    pub fn input_cells(&self, layer: usize) -> usize {
        match layer.checked_sub(1).and_then(|p| self.convs.get(p)) {
            None => self.plane_len,
            Some(prev) => prev.regions.len() * prev.out_cells(),
        }
    }

    /// The im2col gather table of region `region` of conv layer `layer` (0-based): for every
    /// output cell (row-major), `taps` entries, one per filter tap `(ky, kx)` (row-major):
    /// the input cell the tap reads (see [`Plan::input_cells`]), or [`PAD`] for zero padding
    /// and for the taps from `fh * fw` to `taps`. Fails if the plan is inconsistent (a cell
    /// outside the input, a filter larger than `taps`).
    pub fn gather(&self, layer: usize, region: usize, taps: usize) -> Result<Vec<u32>> {
        let bad = |reason: String| ModelError::Architecture {
            arch: self.config.arch,
            reason: format!("conv{}: {reason}", layer + 1),
        };
        let r = self
            .convs
            .get(layer)
            .and_then(|c| c.regions.get(region))
            .ok_or_else(|| bad(format!("no region {region}")))?;
        let filter = r.fh * r.fw;
        let input_cells = self.input_cells(layer);
        if filter > taps || input_cells >= PAD as usize {
            return Err(bad(format!(
                "{}: a {}x{} filter in {taps} taps over {input_cells} input cells",
                r.name, r.fh, r.fw
            )));
        }
        let mut table = Vec::with_capacity(r.out_h * r.out_w * taps);
        for (oy, ox) in (0..r.out_h).flat_map(|oy| (0..r.out_w).map(move |ox| (oy, ox))) {
            for t in 0..filter {
                let cell = self.tap_source(layer, r, oy + t / r.fw, ox + t % r.fw);
                match cell {
                    Some(c) if c >= input_cells => {
                        return Err(bad(format!("{}: a tap reads past the input", r.name)))
                    }
                    Some(c) => table.push(c as u32),
                    None => table.push(PAD),
                }
            }
            table.resize(table.len() + taps - filter, PAD);
        }
        Ok(table)
    }

    /// The input cell region `r` of conv layer `layer` reads at `(y, x)` of its input map,
    /// `None` for padding; `Some(usize::MAX)` where the plan points nowhere.
    fn tap_source(&self, layer: usize, r: &ConvRegion, y: usize, x: usize) -> Option<usize> {
        let (src, sy, sx) = r.cells.get(y * r.in_w + x).copied().flatten()?;
        let (src, sy, sx) = (src as usize, sy as usize, sx as usize);
        let cell = match layer.checked_sub(1) {
            None => self
                .input
                .get(src)
                .map(|p| (p.row + sy) * self.map_cols + p.col + sx),
            Some(prev) => {
                let prev = &self.convs[prev];
                prev.regions
                    .get(src)
                    .map(|s| src * prev.out_cells() + sy * s.out_w + sx)
            }
        };
        Some(cell.unwrap_or(usize::MAX))
    }
}

impl ConvPlan {
    /// Shape of region `r`'s weight as files hold it: `(out, in, fh, fw)`.
    pub fn weight_shape(&self, r: &ConvRegion) -> [usize; 4] {
        [self.out_channels, self.in_channels, r.fh, r.fw]
    }

    /// Largest `fh * fw` over the regions.
    pub fn max_taps(&self) -> usize {
        self.regions.iter().map(|r| r.fh * r.fw).max().unwrap_or(0)
    }
}

/// A region's weight as files hold it, `(out, in, fh, fw)` (`shape`), as the im2col matrix
/// `(fh * fw * in, out)` the gathered columns multiply, row-major: row `(ky * fw + kx) * in +
/// c` is filter tap `(ky, kx)` of input channel `c`, the order [`Plan::gather`] lays a
/// receptive field out in. (The candle layer builds the same matrix with tensor ops, so
/// that gradients flow through it.)
pub fn pack_conv_weight(w: &[f32], shape: [usize; 4]) -> Vec<f32> {
    let mut p = vec![0.0; w.len()];
    for (file, packed) in conv_weight_order(shape) {
        p[packed] = w[file];
    }
    p
}

/// The inverse of [`pack_conv_weight`].
pub fn unpack_conv_weight(p: &[f32], shape: [usize; 4]) -> Vec<f32> {
    let mut w = vec![0.0; p.len()];
    for (file, packed) in conv_weight_order(shape) {
        w[file] = p[packed];
    }
    w
}

/// `(index in the file layout, index in the packed layout)` of every weight of `shape`.
fn conv_weight_order([o, i, fh, fw]: [usize; 4]) -> impl Iterator<Item = (usize, usize)> {
    (0..o * i * fh * fw).map(move |file| {
        let (kx, rest) = (file % fw, file / fw);
        let (ky, rest) = (rest % fh, rest / fh);
        let (c, oc) = (rest % i, rest / i);
        (file, ((ky * fw + kx) * i + c) * o + oc)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arch::{Arch, NetConfig};
    use tactile_layout::Layout;

    #[test]
    fn packing_is_tap_major_and_round_trips() {
        let shape = [3, 2, 2, 3];
        let w: Vec<f32> = (0..36).map(|v| v as f32).collect();
        let p = pack_conv_weight(&w, shape);
        // Output 1, channel 1, tap (1, 2): file index ((1 * 2 + 1) * 2 + 1) * 3 + 2 = 23,
        // packed row (1 * 3 + 2) * 2 + 1 = 11, column 1.
        assert_eq!(p[11 * 3 + 1], 23.0);
        assert_eq!(unpack_conv_weight(&p, shape), w);
    }

    /// Conv1 of architecture I reads the hand map itself: each tap at `(oy + ky, ox + kx)`,
    /// padding where the layout has no patch.
    #[test]
    fn the_first_gather_reads_the_hand_map() {
        let layout = Layout::default_layout().unwrap();
        let plan = Plan::generate(&NetConfig::new(Arch::I, 20), &layout).unwrap();
        let r = &plan.convs[0].regions[0];
        let taps = r.fh * r.fw + 2;
        let table = plan.gather(0, 0, taps).unwrap();
        assert_eq!(table.len(), r.out_h * r.out_w * taps);
        for (oy, ox) in [(0, 0), (3, 5), (9, 7)] {
            let at = &table[(oy * r.out_w + ox) * taps..][..taps];
            for (t, &cell) in at.iter().enumerate() {
                if t >= r.fh * r.fw {
                    assert_eq!(cell, PAD);
                    continue;
                }
                let (y, x) = (oy + t / r.fw, ox + t % r.fw);
                match layout.patch_at(y as u16, x as u16) {
                    Some(_) => assert_eq!(cell as usize, y * plan.map_cols + x),
                    None => assert_eq!(cell, PAD),
                }
            }
        }
        assert!(plan.gather(0, 0, r.fh * r.fw - 1).is_err());
        assert!(plan.gather(0, 1, taps).is_err());
    }
}
