//! Mesh deblocking (section 3 of the paper).
