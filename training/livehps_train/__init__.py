"""livehps training code. `livehps_train.body` is the body model (the same FK and LBS as the
Rust `livehps::body`)."""
