//! A counting global allocator: proves the hot paths allocate nothing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: defers to the system allocator; only counts calls on the current thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made on this thread while `f` runs.
pub fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(|c| c.get());
    f();
    ALLOCATIONS.with(|c| c.get()) - before
}

#[test]
fn fk_jacobian_and_derivative_allocate_nothing() {
    for model in crate::common::example_robots_and_mimic() {
        let mut data = pursuit_core::Data::new(&model);
        let n = model.nq();
        let q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
        let qd: Vec<f64> = (0..n).map(|i| 0.2 - 0.05 * i as f64).collect();
        let count = allocations_in(|| {
            for k in 0..1000 {
                let _ = std::hint::black_box(pursuit_core::kinematics(&model, &mut data, &q, &qd));
                let _ =
                    std::hint::black_box(pursuit_core::forward_kinematics(&model, &mut data, &q));
                std::hint::black_box(k);
            }
        });
        assert_eq!(count, 0, "{}: {count} allocations", model.name);
    }
    // The counter works.
    assert!(allocations_in(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
}

#[test]
fn controller_tick_allocates_nothing() {
    use nalgebra::Vector3;
    use pursuit_core::control::controller::{ControllerParams, PursuitController, TickInput};
    use pursuit_core::control::lambda::{Coefficients, LambdaPolicy};
    for model in crate::common::example_robots_and_mimic() {
        let mut params = ControllerParams::default_for(&model);
        if let LambdaPolicy::Adaptive(a) = &mut params.lambda {
            a.coefficients = Coefficients::Paper; // the lagged-estimate path too
        }
        if !model.mimic_joints().is_empty() {
            params.ramp = 100.0; // the approach ramp's path too (active over the whole count)
        }
        let ctrl = PursuitController::new(&model, params);
        let n = model.nq();
        let q: Vec<f64> = (0..n).map(|i| 0.2 + 0.1 * i as f64).collect();
        let qd: Vec<f64> = (0..n).map(|i| 0.1 - 0.03 * i as f64).collect();
        let mut state = ctrl.init(&q, &qd);
        let mut target = pursuit_core::TargetState::at_rest(Vector3::new(0.5, 0.2, 0.6));
        target.velocity = Vector3::new(0.1, -0.3, 0.0);
        let count = allocations_in(|| {
            for _ in 0..1000 {
                let out = ctrl.step(
                    &mut state,
                    &TickInput {
                        q: &q,
                        qd: &qd,
                        target: &target,
                    },
                    0.004,
                );
                std::hint::black_box(out);
            }
        });
        assert_eq!(
            count, 0,
            "{}: {count} allocations per 1000 ticks",
            model.name
        );
    }
}

#[test]
fn servo_ff_tick_allocates_nothing() {
    use nalgebra::Vector3;
    use pursuit_core::control::controller::{ControllerParams, ProgramState};
    use pursuit_core::control::servo_ff::{step, ServoFfInput, ServoFfParams, DEFAULT_SERVO_GAIN};
    for model in crate::common::example_robots_and_mimic() {
        let params = ControllerParams::default_for(&model);
        let sp = ServoFfParams {
            gain: DEFAULT_SERVO_GAIN,
            law: params.law,
        };
        let limits = params.limits.expect("default limits");
        let n = model.nq();
        let q: Vec<f64> = (0..n).map(|i| 0.2 + 0.1 * i as f64).collect();
        let qd: Vec<f64> = (0..n).map(|i| 0.1 - 0.03 * i as f64).collect();
        let mut data = pursuit_core::Data::new(&model);
        let mut program = ProgramState::new(&q, &qd);
        let mut target = pursuit_core::TargetState::at_rest(Vector3::new(0.5, 0.2, 0.6));
        target.velocity = Vector3::new(0.1, -0.3, 0.0);
        target.angular_velocity = Vector3::new(0.0, 0.2, 0.1);
        let count = allocations_in(|| {
            for k in 0..1000 {
                let input = ServoFfInput {
                    q: &q,
                    qd: &qd,
                    target: &target,
                    // Both paths: with and without the limits block.
                    limits: (k % 2 == 0).then_some(&limits),
                    dt: 0.004,
                };
                let out = step(&sp, &model, &mut data, &mut program, &input);
                std::hint::black_box(out.ok());
            }
        });
        assert_eq!(
            count, 0,
            "{}: {count} allocations per 1000 ticks",
            model.name
        );
    }
}
