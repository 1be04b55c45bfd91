//! Tests.

use super::encode::{Palette, TRANSPARENT};
use super::*;

#[test]
fn every_drawing_colour_is_exact_in_the_palette() {
    let p = Palette::new();
    let flat = p.flat();
    let mut q = Palette::new().quantizer();
    for c in colors::ALL {
        let i = q.index([c.0, c.1, c.2]) as usize;
        assert_eq!(&flat[3 * i..3 * i + 3], &[c.0, c.1, c.2]);
        assert_ne!(i, TRANSPARENT as usize);
    }
}

#[test]
fn the_track_keeps_the_latest_sample_and_bounded_memory() {
    let mut t = ReplayTrack::new(1, 10);
    for i in 0..1001 {
        t.push(ReplaySample {
            t: i as f64,
            q: [0.0; MAX_DOF],
            target: None,
            target_orientation: None,
            e_norm: None,
            sigma_min: None,
        });
    }
    let s = t.samples();
    assert!(s.len() <= 21, "{}", s.len());
    assert_eq!(s[0].t, 0.0);
    assert_eq!(s[s.len() - 1].t, 1000.0);
    assert!(s.windows(2).all(|w| w[0].t < w[1].t));
}

#[test]
fn changed_box_finds_the_differing_pixels() {
    let a = vec![0u8; 12];
    let mut b = a.clone();
    let none = changed_box(&a, &b, 4, 3, 1);
    assert!(none.2 < none.0);
    b[5] = 1; // (1, 1)
    b[10] = 1; // (2, 2)
    assert_eq!(changed_box(&a, &b, 4, 3, 1), (1, 1, 2, 2));
    assert_eq!(changed_box(&a, &b, 2, 2, 3), (1, 0, 1, 1));
}
