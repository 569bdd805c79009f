//! Content-addressed blob store with action keys. Knows nothing of geometry.
