//! The fast path allocates nothing per frame: a counting global allocator around the
//! system one, in a test binary of its own (one test, so no other test allocates meanwhile).

use std::alloc::{GlobalAlloc, Layout as AllocLayout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use candle_core::Device;
use tactile_layout::Layout;
use tactile_model::{Arch, Backend, Model, NetConfig, Task};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call to `System` unchanged; counting touches only an atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: AllocLayout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: AllocLayout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: AllocLayout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..100 {
            m.predict_into(&frame, &mut probs).unwrap();
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(
            after - before,
            0,
            "{arch} {backend}: allocations in 100 forwards"
        );
    }
}
