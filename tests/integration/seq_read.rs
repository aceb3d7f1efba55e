//! OBJ/PLY frame sequences from files written here.

use coddyac::seq::{list_frames, read_sequence, SeqError};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("coddyac-seq-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn obj(k: usize) -> String {
    let s = k as f32 * 0.5;
    format!("v 0 0 0\nv {} 0 0\nv 0 {} 0\nv 1 1 {s}\nf 1 2 3\nf 2 4 3\n", 1.0 + s, 1.0 + s)
}

#[test]
fn folder_of_objs_in_natural_order() {
    let d = dir("objs");
    // Written out of order, names with unpadded numbers: frame10 must come last.
    for k in [10usize, 2, 1, 0] {
        std::fs::write(d.join(format!("frame{k}.obj")), obj(k)).unwrap();
    }
    std::fs::write(d.join("notes.txt"), "not a frame").unwrap();
    let a = read_sequence(&d, 25.0).unwrap();
    assert_eq!((a.vertex_count, a.frame_count, a.triangles.len()), (4, 4, 2));
    assert_eq!(a.position(3, 1), [6.0, 0.0, 0.0]); // frame10: 1 + 5
    assert_eq!(a.position(2, 1), [2.0, 0.0, 0.0]); // frame2
    assert_eq!(a.times[1], 1.0 / 25.0);
    a.validate().unwrap();
    // A glob picks a subset.
    let files = list_frames(&d.join("frame1*.obj")).unwrap();
    let names: Vec<_> = files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["frame1.obj", "frame10.obj"]);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn ply_sequence_ascii_and_binary_mixed() {
    let d = dir("ply");
    let header = |fmt: &str| format!("ply\nformat {fmt} 1.0\ncomment test\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n");
    std::fs::write(d.join("f_01.ply"), format!("{}0 0 0 255\n1 0 0 0\n0 1 0 9\n3 0 1 2\n", header("ascii"))).unwrap();
    let mut bin = header("binary_little_endian").into_bytes();
    for (i, p) in [[0.0f32, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]].iter().enumerate() {
        p.iter().for_each(|x| bin.extend(x.to_le_bytes()));
        bin.push(i as u8);
    }
    bin.push(3);
    [0u32, 1, 2].iter().for_each(|i| bin.extend(i.to_le_bytes()));
    std::fs::write(d.join("f_02.ply"), &bin).unwrap();
    let a = read_sequence(&d, 30.0).unwrap();
    assert_eq!((a.vertex_count, a.frame_count), (3, 2));
    assert_eq!(a.position(1, 2), [0.0, 1.0, 1.0]);
    assert_eq!(a.triangles, vec![[0, 1, 2]]);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn mismatches_name_the_file_and_line() {
    let d = dir("bad");
    std::fs::write(d.join("a1.obj"), obj(0)).unwrap();
    std::fs::write(d.join("a2.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = read_sequence(&d, 30.0).unwrap_err();
    assert!(matches!(e, SeqError::Mismatch { .. }) && e.to_string().contains("a2.obj") && e.to_string().contains("3 vertices"), "{e}");
    std::fs::write(d.join("a2.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 3 2\nf 2 4 3\n").unwrap();
    let e = read_sequence(&d, 30.0).unwrap_err().to_string();
    assert!(e.contains("a2.obj") && e.contains("faces differ"), "{e}");
    std::fs::write(d.join("a2.obj"), "v 0 0 0\nv 1 x 0\n").unwrap();
    let e = read_sequence(&d, 30.0).unwrap_err().to_string();
    assert!(e.contains("a2.obj:2") && e.contains("bad coordinate"), "{e}");
    let e = read_sequence(&d.join("zzz*.obj"), 30.0).unwrap_err().to_string();
    assert!(e.contains("no OBJ or PLY frames"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
