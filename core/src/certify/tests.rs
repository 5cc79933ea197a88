use super::*;
use crate::pong::serve;

#[test]
fn ordered_keys_follow_the_numbers_and_invert() {
    let values = [-1.0f32, -0.03, -1e-40, -0.0, 0.0, 1e-40, 0.02, 1.0];
    for pair in values.windows(2) {
        assert!(ordered(pair[0]) < ordered(pair[1]), "{pair:?}");
    }
    for v in values {
        assert_eq!(from_ordered(ordered(v)).to_bits(), v.to_bits());
    }
}

#[test]
fn every_drawn_serve_lies_in_the_serve_space() {
    let config = PongConfig::default();
    let space = ServeSpace::of(&config);
    for seed in 0..200_000u64 {
        let s = serve(&config, seed);
        let coords = [s.ball_x, s.ball_vx, s.ball_vy, s.paddle_x];
        assert!(space.bounds.contains(&coords), "seed {seed}: {coords:?}");
    }
}

#[test]
fn halves_share_no_serve_and_fill_the_box() {
    let b = ServeBox { lo: [0.1, -0.01, -0.02, 0.3], hi: [0.2, 0.01, -0.015, 0.4] };
    for d in 0..4 {
        let (x, y) = b.split(d).unwrap();
        assert_eq!(x.hi[d].next_up(), y.lo[d]);
        assert!(x.lo[d] < x.hi[d] && y.lo[d] < y.hi[d]);
        assert!((x.volume() + y.volume() - b.volume()).abs() <= 1e-12 * b.volume());
    }
    let two = ServeBox { lo: [0.5; 4], hi: [0.5f32.next_up(); 4] };
    let (x, y) = two.split(0).unwrap();
    assert_eq!((x.hi[0], y.lo[0]), (0.5, 0.5f32.next_up()));
    assert!(x.split(0).is_none());
}

#[test]
fn bisection_finds_the_ends_of_monotone_predicates() {
    let cut = 0.0123f32;
    assert_eq!(last_true(-1.0, 1.0, |v| v <= cut), Some(cut));
    assert_eq!(first_true(-1.0, 1.0, |v| v > cut), Some(cut.next_up()));
    assert_eq!(last_true(0.5, 1.0, |v| v < 0.1), None);
    assert_eq!(first_true(-1.0, -0.5, |v| v > 0.0), None);
}
