//! The fast path allocates nothing per frame: a counting global allocator around the
//! system one, in a test binary of its own (one test, so no other test allocates meanwhile).

use candle_core::Device;
use tactile_layout::Layout;
use tactile_model::{Arch, Backend, Model, NetConfig, Task};

#[global_allocator]
static GLOBAL: tactile_alloc::Counting<std::alloc::System> =
    tactile_alloc::Counting::new(std::alloc::System);

#[test]
fn predict_into_allocates_nothing_in_steady_state() {
    let layout = Layout::default_layout().unwrap();
    for (arch, task, backend) in [
        (Arch::IV, Task::Object, Backend::Fast),
        (Arch::I, Task::Properties, Backend::FastBf16),
    ] {
        let labels: Vec<String> = (0..9).map(|i| format!("l{i}")).collect();
        let config = NetConfig {
            standardize: true,
            ..NetConfig::new(arch, labels.len())
        };
        let m = Model::new_random(&layout, config, task, labels, 1, &Device::Cpu)
            .unwrap()
            .with_backend(backend)
            .unwrap();
        let frame: Vec<f32> = (0..layout.len()).map(|i| (i % 7) as f32 * 0.1).collect();
        let mut probs = vec![0.0; 9];
        m.predict_into(&frame, &mut probs).unwrap();
        let before = tactile_alloc::allocations();
        for _ in 0..100 {
            m.predict_into(&frame, &mut probs).unwrap();
        }
        let after = tactile_alloc::allocations();
        assert_eq!(
            after - before,
            0,
            "{arch} {backend}: allocations in 100 forwards"
        );
    }
}
