"""The vehicle's state from motion-capture poses: what the runtime flies on and training models."""
