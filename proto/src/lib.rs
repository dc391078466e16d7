//! Wire types of the facedit service: REST bodies and WebSocket messages under `/v1`.
//! No logic lives here; the service converts these at its HTTP edge.
