//! Appearance features for terrain patches: normalised colour, textons, Isomap with out-of-sample embedding.
