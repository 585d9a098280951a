"""Network layer: key expressions, message codec, HMAC signing, replay guard, Zenoh sessions."""
