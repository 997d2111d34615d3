"""Classical controllers: the reference the learned policy is compared with."""
