//! The live view of Pong games as a standard `visualization_msgs/MarkerArray`, for RViz and
//! Foxglove: pure drawing code, no network.
//!
//! Game `i` is drawn in the `z = 0` plane of `frame_id`, shifted by `i * width * 1.2` along x
//! so the games lie side by side, with one field unit drawn as one metre. Each game has four
//! markers, one per namespace ([`NS_FIELD`], [`NS_PADDLE`], [`NS_OPPONENT`], [`NS_BALL`]) with
//! id `4 * i + k`: ids are unique across the whole array and stable from frame to frame, so a
//! viewer updates every marker in place, and the namespaces let it show or hide each kind.
//! Every marker lives [`LIFETIME`]: a game that is no longer drawn disappears shortly after.

use std::time::Duration;

use fmrl_core::pong::{PongConfig, PongState};
use pong_msgs::view::{
    ColorRGBA, Header, Marker, MarkerArray, Point, Pose, Quaternion, Time, Vector3,
};

/// Namespace of the field outlines.
pub const NS_FIELD: &str = "field";
/// Namespace of the agent's paddles.
pub const NS_PADDLE: &str = "paddle";
/// Namespace of the opponent's paddles.
pub const NS_OPPONENT: &str = "opponent";
/// Namespace of the balls.
pub const NS_BALL: &str = "ball";
/// Markers per game.
pub const MARKERS_PER_GAME: usize = 4;
/// Distance between the left edges of neighbouring games, in field widths.
pub const GAME_SPACING: f64 = 1.2;
/// How long a viewer keeps a marker that is not updated.
pub const LIFETIME: Duration = Duration::from_secs(1);

const FIELD_COLOR: ColorRGBA = ColorRGBA { r: 0.8, g: 0.8, b: 0.8, a: 1.0 };
const PADDLE_COLOR: ColorRGBA = ColorRGBA { r: 0.1, g: 0.8, b: 0.2, a: 1.0 };
const OPPONENT_COLOR: ColorRGBA = ColorRGBA { r: 0.9, g: 0.2, b: 0.2, a: 1.0 };
const BALL_COLOR: ColorRGBA = ColorRGBA { r: 1.0, g: 0.85, b: 0.1, a: 1.0 };

/// Where game `index` starts along x.
pub fn game_offset(index: usize, config: &PongConfig) -> f64 {
    index as f64 * f64::from(config.width) * GAME_SPACING
}

/// The markers of `states` (game `i` is `states[i]`): per game the field outline
/// (LINE_STRIP), the agent's paddle at `y = 0` and the opponent's at `y = height` (CUBE, as wide
/// as a paddle) and the ball (SPHERE at the ball's position). No games give an empty array.
pub fn game_markers(
    states: &[PongState],
    config: &PongConfig,
    frame_id: &str,
    stamp: Time,
) -> MarkerArray {
    let width = f64::from(config.width);
    let height = f64::from(config.height);
    let line = 0.01 * width.min(height);
    let paddle = Vector3 {
        x: 2.0 * f64::from(config.paddle_half_width),
        y: 0.02 * height,
        z: 0.02 * height,
    };
    let ball_diameter = 0.03 * width.min(height);
    let ball = Vector3 { x: ball_diameter, y: ball_diameter, z: ball_diameter };
    let header = Header { stamp, frame_id: frame_id.to_string() };
    let marker = |ns: &str, id: usize, shape: i32, position: Point, scale, color| Marker {
        header: header.clone(),
        ns: ns.to_string(),
        id: i32::try_from(id).unwrap_or(i32::MAX),
        r#type: shape,
        action: Marker::ADD,
        pose: Pose { position, orientation: Quaternion::default() },
        scale,
        color,
        lifetime: LIFETIME.into(),
        ..Marker::default()
    };
    let mut markers = Vec::with_capacity(states.len() * MARKERS_PER_GAME);
    for (i, s) in states.iter().enumerate() {
        let x0 = game_offset(i, config);
        let id = i * MARKERS_PER_GAME;
        let mut field = marker(
            NS_FIELD,
            id,
            Marker::LINE_STRIP,
            Point { x: x0, y: 0.0, z: 0.0 },
            Vector3 { x: line, y: 0.0, z: 0.0 },
            FIELD_COLOR,
        );
        field.points = [(0.0, 0.0), (width, 0.0), (width, height), (0.0, height), (0.0, 0.0)]
            .into_iter()
            .map(|(x, y)| Point { x, y, z: 0.0 })
            .collect();
        markers.push(field);
        markers.push(marker(
            NS_PADDLE,
            id + 1,
            Marker::CUBE,
            Point { x: x0 + f64::from(s.paddle_x), y: 0.0, z: 0.0 },
            paddle,
            PADDLE_COLOR,
        ));
        markers.push(marker(
            NS_OPPONENT,
            id + 2,
            Marker::CUBE,
            Point { x: x0 + f64::from(s.opponent_x), y: height, z: 0.0 },
            paddle,
            OPPONENT_COLOR,
        ));
        markers.push(marker(
            NS_BALL,
            id + 3,
            Marker::SPHERE,
            Point { x: x0 + f64::from(s.ball_x), y: f64::from(s.ball_y), z: 0.0 },
            ball,
            BALL_COLOR,
        ));
    }
    MarkerArray { markers }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use fmrl_core::pong::serve;

    use super::*;

    fn games(n: u64) -> (Vec<PongState>, PongConfig) {
        let config = PongConfig::default();
        ((0..n).map(|seed| serve(&config, seed)).collect(), config)
    }

    fn find<'a>(view: &'a MarkerArray, ns: &str, game: usize) -> &'a Marker {
        view.markers
            .iter()
            .find(|m| m.ns == ns && m.id as usize / MARKERS_PER_GAME == game)
            .unwrap_or_else(|| panic!("no {ns} marker for game {game}"))
    }

    #[test]
    fn no_games_give_an_empty_array() {
        let config = PongConfig::default();
        assert!(game_markers(&[], &config, "map", Time::default()).markers.is_empty());
    }

    #[test]
    fn ids_are_unique_and_stable() {
        let (states, config) = games(5);
        let view = game_markers(&states, &config, "map", Time { sec: 1, nanosec: 2 });
        assert_eq!(view.markers.len(), 5 * MARKERS_PER_GAME);
        let ids: HashSet<i32> = view.markers.iter().map(|m| m.id).collect();
        assert_eq!(ids.len(), view.markers.len(), "ids must be unique");
        // Another frame of the same games (moved on) keeps every (ns, id).
        let mut later = states.clone();
        for s in &mut later {
            s.ball_y -= 0.1;
        }
        let again = game_markers(&later, &config, "map", Time { sec: 2, nanosec: 0 });
        let pairs = |v: &MarkerArray| -> Vec<(String, i32)> {
            v.markers.iter().map(|m| (m.ns.clone(), m.id)).collect()
        };
        assert_eq!(pairs(&view), pairs(&again));
        for m in &view.markers {
            assert_eq!(m.header.frame_id, "map");
            assert_eq!(m.header.stamp, Time { sec: 1, nanosec: 2 });
            assert_eq!(m.action, Marker::ADD);
            assert_eq!(m.lifetime, LIFETIME.into());
            assert_eq!(m.pose.orientation.w, 1.0, "identity orientation");
            assert!(m.color.a > 0.0, "visible");
        }
    }

    #[test]
    fn the_ball_is_at_the_ball_position() {
        let (states, config) = games(3);
        let view = game_markers(&states, &config, "map", Time::default());
        for (i, s) in states.iter().enumerate() {
            let ball = find(&view, NS_BALL, i);
            assert_eq!(ball.r#type, Marker::SPHERE);
            assert_eq!(ball.pose.position.x, game_offset(i, &config) + f64::from(s.ball_x));
            assert_eq!(ball.pose.position.y, f64::from(s.ball_y));
            assert_eq!(ball.pose.position.z, 0.0);
        }
        assert_eq!(game_offset(2, &config), 2.0 * 1.2);
    }

    #[test]
    fn paddles_are_at_their_x_on_their_lines() {
        let (states, config) = games(3);
        let view = game_markers(&states, &config, "map", Time::default());
        for (i, s) in states.iter().enumerate() {
            let x0 = game_offset(i, &config);
            let paddle = find(&view, NS_PADDLE, i);
            assert_eq!(paddle.r#type, Marker::CUBE);
            assert_eq!(paddle.pose.position.x, x0 + f64::from(s.paddle_x));
            assert_eq!(paddle.pose.position.y, 0.0);
            assert_eq!(paddle.scale.x, 2.0 * f64::from(config.paddle_half_width));
            let opponent = find(&view, NS_OPPONENT, i);
            assert_eq!(opponent.r#type, Marker::CUBE);
            assert_eq!(opponent.pose.position.x, x0 + f64::from(s.opponent_x));
            assert_eq!(opponent.pose.position.y, f64::from(config.height));
        }
    }

    #[test]
    fn the_field_outline_is_closed_and_games_do_not_overlap() {
        let (states, config) = games(2);
        let view = game_markers(&states, &config, "map", Time::default());
        let first = find(&view, NS_FIELD, 0);
        let second = find(&view, NS_FIELD, 1);
        assert_eq!(first.r#type, Marker::LINE_STRIP);
        assert_eq!(first.points.len(), 5);
        assert_eq!(first.points.first(), first.points.last());
        assert!(first.scale.x > 0.0, "a LINE_STRIP needs a line width");
        let right_edge = first.pose.position.x + f64::from(config.width);
        assert!(second.pose.position.x > right_edge);
    }
}
