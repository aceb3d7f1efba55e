//! OBJ and PLY frame sequences.
