//! LAGR-like simulated world and rover: terrain, stereo renderer, sensor noise, bag writing.
