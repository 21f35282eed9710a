//! Colour maps.

/// An RGB colour.
pub type Rgb = [u8; 3];

fn lerp(stops: &[(f32, Rgb)], t: f32) -> Rgb {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    for w in stops.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t <= t1 {
            let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
            let mix = |a: u8, b: u8| (a as f32 + (b as f32 - a as f32) * f).round() as u8;
            return [mix(c0[0], c1[0]), mix(c0[1], c1[1]), mix(c0[2], c1[2])];
        }
    }
    stops.last().map_or([0, 0, 0], |s| s.1)
}

/// Blue (0) through cyan, green and yellow to red (1): the "jet" map of the paper's
/// Grad-CAM++ pictures ("blue to red represent the lowest to highest values").
pub fn blue_to_red(t: f32) -> Rgb {
    const STOPS: [(f32, Rgb); 6] = [
        (0.0, [0, 0, 143]),
        (0.125, [0, 0, 255]),
        (0.375, [0, 255, 255]),
        (0.625, [255, 255, 0]),
        (0.875, [255, 0, 0]),
        (1.0, [128, 0, 0]),
    ];
    lerp(&STOPS, t)
}

/// Guided Grad-CAM++ style: mid grey for 0, each axis (x, y, z in -1..1) pushing its own
/// channel (red, green, blue) up or down, so unimportant taxels stay grey and the taxels the
/// network looks at show in colour (the paper's Fig. 8).
pub fn guided(v: [f32; 3]) -> Rgb {
    let c = |x: f32| {
        let x = if x.is_finite() {
            x.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        (128.0 + 127.0 * x).round() as u8
    };
    [c(v[0]), c(v[1]), c(v[2])]
}

/// Dark blue-black (0) through purple and orange to pale yellow (1): forces on the hand.
pub fn heat(t: f32) -> Rgb {
    const STOPS: [(f32, Rgb); 5] = [
        (0.0, [20, 12, 46]),
        (0.25, [87, 16, 110]),
        (0.5, [188, 55, 84]),
        (0.75, [249, 142, 9]),
        (1.0, [252, 255, 164]),
    ];
    lerp(&STOPS, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blue_to_red_ends_and_middle() {
        let lo = blue_to_red(0.0);
        let hi = blue_to_red(0.95);
        assert!(lo[2] > 100 && lo[0] == 0, "{lo:?}");
        assert!(hi[0] > 150 && hi[2] == 0, "{hi:?}");
        assert_eq!(blue_to_red(f32::NAN), blue_to_red(0.0));
        assert_eq!(blue_to_red(2.0), blue_to_red(1.0));
    }

    #[test]
    fn guided_is_grey_at_zero() {
        assert_eq!(guided([0.0; 3]), [128, 128, 128]);
        assert_eq!(guided([1.0, -1.0, 0.0]), [255, 1, 128]);
    }

    #[test]
    fn heat_brightens() {
        let sum = |c: Rgb| c.iter().map(|&v| v as u32).sum::<u32>();
        assert!(sum(heat(0.0)) < sum(heat(0.5)) && sum(heat(0.5)) < sum(heat(1.0)));
    }
}
