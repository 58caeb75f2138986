//! Helpers shared by the workspace end-to-end tests in this folder.
