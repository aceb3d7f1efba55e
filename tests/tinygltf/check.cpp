// tinygltf-check: what a C++ engine embedding tinygltf reads from a glTF file.
//
// Build (Debian 12, package libtinygltf-dev 2.7.0, which ships a shared library, so no
// TINYGLTF_IMPLEMENTATION here):
//     g++ -O2 -std=c++17 check.cpp -o tinygltf-check -ltinygltf
// Usage:
//     tinygltf-check FILE.glb|FILE.gltf
//
// For every mesh it emits one record per (primitive, animation channel driving the `weights` of a
// node that instantiates the mesh). A mesh no such channel drives gets one static record (one
// frame at time 0, with the node's default weights, else the mesh's, else zeros).
// For each key time t_k of the channel's sampler the positions are
//     p = POSITION + sum_i w_i(t_k) * target_i.POSITION
// evaluated in float32 in target order i = 0..K-1, with terms whose weight is exactly 0 skipped
// (as engines do; it also keeps one-hot frames bitwise equal to base + target).
// w_i(t_k) is the sampler output at key k (STEP and LINEAR: element k*K+i; CUBICSPLINE: the value
// of the [in-tangent, value, out-tangent] triple, element k*3K+K+i). Accessors may be strided,
// sparse, without bufferView (zeros), or (normalised) integers, which are converted as in the glTF
// spec (e.g. unsigned byte c/255, signed short max(c/32767, -1)).
//
// Output on stdout (binary, little-endian; header lines are ASCII ending in '\n'):
//     tinygltf-check 1\n
//     then per record:
//     primitive mesh=M primitive=P node=N animation=A channel=C interpolation=I mode=MODE
//               targets=K frames=F vertices=V triangles=T\n        (one line)
//     F   x float32   key times (static: 0)
//     F*V*3 float32   positions, frame-major: [(f*V+v)*3+c]
//     T*3 x uint32    triangle vertex indices (TRIANGLES, strips and fans converted to a list,
//                     non-indexed primitives numbered 0..V-1; T=0 for points and lines)
//     and finally:
//     end primitives=R\n
// N, A and C are -1 where not applicable; I is STEP, LINEAR, CUBICSPLINE or NONE (static).
//
// Exit status: 0 ok; 1 tinygltf could not load the file (its error message on stderr);
// 2 usage; 3 the file loaded but its data is inconsistent (message on stderr).
#include <tiny_gltf.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

struct DataError : std::runtime_error {
  explicit DataError(const std::string &m) : std::runtime_error(m) {}
};

// We only need geometry: skip image decoding (faster, and no failure on formats stb lacks).
bool skip_image(tinygltf::Image *, const int, std::string *, std::string *, int, int,
                const unsigned char *, int, void *) {
  return true;
}

size_t component_size(int ct) {
  switch (ct) {
    case TINYGLTF_COMPONENT_TYPE_BYTE:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
      return 1;
    case TINYGLTF_COMPONENT_TYPE_SHORT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT:
      return 2;
    case TINYGLTF_COMPONENT_TYPE_INT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
    case TINYGLTF_COMPONENT_TYPE_FLOAT:
      return 4;
    default:
      throw DataError("unsupported component type " + std::to_string(ct));
  }
}

size_t type_components(int type) {
  switch (type) {
    case TINYGLTF_TYPE_SCALAR: return 1;
    case TINYGLTF_TYPE_VEC2: return 2;
    case TINYGLTF_TYPE_VEC3: return 3;
    case TINYGLTF_TYPE_VEC4: return 4;
    case TINYGLTF_TYPE_MAT2: return 4;
    case TINYGLTF_TYPE_MAT3: return 9;
    case TINYGLTF_TYPE_MAT4: return 16;
    default: throw DataError("unsupported accessor type " + std::to_string(type));
  }
}

// One component read from bytes (little-endian), as float, normalised if asked.
float read_component(const unsigned char *p, int ct, bool normalized) {
  switch (ct) {
    case TINYGLTF_COMPONENT_TYPE_FLOAT: {
      float f;
      std::memcpy(&f, p, 4);
      return f;
    }
    case TINYGLTF_COMPONENT_TYPE_BYTE: {
      int8_t c;
      std::memcpy(&c, p, 1);
      return normalized ? std::fmax(static_cast<float>(c) / 127.0f, -1.0f) : static_cast<float>(c);
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: {
      uint8_t c = *p;
      return normalized ? static_cast<float>(c) / 255.0f : static_cast<float>(c);
    }
    case TINYGLTF_COMPONENT_TYPE_SHORT: {
      int16_t c;
      std::memcpy(&c, p, 2);
      return normalized ? std::fmax(static_cast<float>(c) / 32767.0f, -1.0f) : static_cast<float>(c);
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
      uint16_t c;
      std::memcpy(&c, p, 2);
      return normalized ? static_cast<float>(c) / 65535.0f : static_cast<float>(c);
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
      uint32_t c;
      std::memcpy(&c, p, 4);
      return static_cast<float>(c);
    }
    case TINYGLTF_COMPONENT_TYPE_INT: {
      int32_t c;
      std::memcpy(&c, p, 4);
      return static_cast<float>(c);
    }
    default:
      throw DataError("unsupported component type " + std::to_string(ct));
  }
}

uint32_t read_index(const unsigned char *p, int ct) {
  switch (ct) {
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return *p;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
      uint16_t c;
      std::memcpy(&c, p, 2);
      return c;
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
      uint32_t c;
      std::memcpy(&c, p, 4);
      return c;
    }
    default:
      throw DataError("index component type must be an unsigned integer, got " + std::to_string(ct));
  }
}

// Bytes of `count` elements of `elem` bytes at `stride` from `offset` inside bufferView `bv`,
// bounds-checked (tinygltf itself checks little of this).
const unsigned char *view_bytes(const tinygltf::Model &m, int bv, size_t offset, size_t count,
                                size_t elem, size_t stride, const std::string &what) {
  if (bv < 0 || static_cast<size_t>(bv) >= m.bufferViews.size())
    throw DataError(what + ": bufferView " + std::to_string(bv) + " does not exist");
  const tinygltf::BufferView &view = m.bufferViews[bv];
  if (view.buffer < 0 || static_cast<size_t>(view.buffer) >= m.buffers.size())
    throw DataError(what + ": buffer " + std::to_string(view.buffer) + " does not exist");
  const std::vector<unsigned char> &data = m.buffers[view.buffer].data;
  if (view.byteOffset > data.size() || view.byteLength > data.size() - view.byteOffset)
    throw DataError(what + ": bufferView " + std::to_string(bv) + " runs past its buffer");
  if (count == 0) return data.data() + view.byteOffset;
  // Last byte needed: offset + (count-1)*stride + elem, computed without overflow.
  if (stride != 0 && count - 1 > (SIZE_MAX / 2) / stride)
    throw DataError(what + ": accessor too large");
  size_t need = offset + (count - 1) * stride + elem;
  if (need < offset || need > view.byteLength)
    throw DataError(what + ": accessor runs past bufferView " + std::to_string(bv) + " (needs " +
                    std::to_string(need) + " bytes, has " + std::to_string(view.byteLength) + ")");
  return data.data() + view.byteOffset + offset;
}

// All components of accessor `index` as floats, count*components, sparse substitution applied.
std::vector<float> read_floats(const tinygltf::Model &m, int index, size_t want_components,
                               const std::string &what) {
  if (index < 0 || static_cast<size_t>(index) >= m.accessors.size())
    throw DataError(what + ": accessor " + std::to_string(index) + " does not exist");
  const tinygltf::Accessor &a = m.accessors[index];
  const std::string name = what + " (accessor " + std::to_string(index) + ")";
  const size_t nc = type_components(a.type);
  if (want_components != 0 && nc != want_components)
    throw DataError(name + ": expected " + std::to_string(want_components) + " components, got " +
                    std::to_string(nc));
  const size_t cs = component_size(a.componentType);
  if (a.count > (SIZE_MAX / 16) / nc) throw DataError(name + ": count too large");
  std::vector<float> out(a.count * nc, 0.0f);  // no bufferView: zeros (then sparse)
  if (a.bufferView >= 0) {
    size_t stride = cs * nc;
    if (static_cast<size_t>(a.bufferView) < m.bufferViews.size() &&
        m.bufferViews[a.bufferView].byteStride != 0)
      stride = m.bufferViews[a.bufferView].byteStride;
    const unsigned char *p = view_bytes(m, a.bufferView, a.byteOffset, a.count, cs * nc, stride, name);
    for (size_t e = 0; e < a.count; ++e)
      for (size_t c = 0; c < nc; ++c)
        out[e * nc + c] = read_component(p + e * stride + c * cs, a.componentType, a.normalized);
  }
  if (a.sparse.isSparse) {
    if (a.sparse.count < 0 || static_cast<size_t>(a.sparse.count) > a.count)
      throw DataError(name + ": sparse count " + std::to_string(a.sparse.count) + " out of range");
    const size_t n = static_cast<size_t>(a.sparse.count);
    const size_t ics = component_size(a.sparse.indices.componentType);
    const unsigned char *ip = view_bytes(m, a.sparse.indices.bufferView,
                                         static_cast<size_t>(a.sparse.indices.byteOffset), n, ics,
                                         ics, name + " sparse indices");
    const unsigned char *vp = view_bytes(m, a.sparse.values.bufferView,
                                         static_cast<size_t>(a.sparse.values.byteOffset), n, cs * nc,
                                         cs * nc, name + " sparse values");
    for (size_t s = 0; s < n; ++s) {
      uint32_t e = read_index(ip + s * ics, a.sparse.indices.componentType);
      if (e >= a.count)
        throw DataError(name + ": sparse index " + std::to_string(e) + " >= count " +
                        std::to_string(a.count));
      for (size_t c = 0; c < nc; ++c)
        out[e * nc + c] = read_component(vp + (s * nc + c) * cs, a.componentType, a.normalized);
    }
  }
  return out;
}

std::vector<uint32_t> read_indices(const tinygltf::Model &m, int index) {
  const std::string name = "indices (accessor " + std::to_string(index) + ")";
  if (index < 0 || static_cast<size_t>(index) >= m.accessors.size())
    throw DataError(name + " does not exist");
  const tinygltf::Accessor &a = m.accessors[index];
  if (a.type != TINYGLTF_TYPE_SCALAR) throw DataError(name + ": must be SCALAR");
  if (a.sparse.isSparse) throw DataError(name + ": sparse index accessors are not handled");
  const size_t cs = component_size(a.componentType);
  size_t stride = cs;
  if (a.bufferView >= 0 && static_cast<size_t>(a.bufferView) < m.bufferViews.size() &&
      m.bufferViews[a.bufferView].byteStride != 0)
    stride = m.bufferViews[a.bufferView].byteStride;
  const unsigned char *p = view_bytes(m, a.bufferView, a.byteOffset, a.count, cs, stride, name);
  std::vector<uint32_t> out(a.count);
  for (size_t e = 0; e < a.count; ++e) out[e] = read_index(p + e * stride, a.componentType);
  return out;
}

// Triangle list of a primitive; strips and fans unrolled as the glTF spec defines them.
std::vector<uint32_t> triangles(const tinygltf::Model &m, const tinygltf::Primitive &prim, size_t vertices) {
  std::vector<uint32_t> idx;
  if (prim.indices >= 0) {
    idx = read_indices(m, prim.indices);
  } else {
    idx.resize(vertices);
    for (size_t v = 0; v < vertices; ++v) idx[v] = static_cast<uint32_t>(v);
  }
  std::vector<uint32_t> tri;
  switch (prim.mode) {
    case TINYGLTF_MODE_TRIANGLES:
      tri.assign(idx.begin(), idx.begin() + static_cast<std::ptrdiff_t>(idx.size() / 3 * 3));
      break;
    case TINYGLTF_MODE_TRIANGLE_STRIP:
      for (size_t i = 0; i + 2 < idx.size(); ++i) {
        // Even triangles (i, i+1, i+2); odd ones swap the first two to keep the winding.
        if (i % 2 == 0) tri.insert(tri.end(), {idx[i], idx[i + 1], idx[i + 2]});
        else tri.insert(tri.end(), {idx[i + 1], idx[i], idx[i + 2]});
      }
      break;
    case TINYGLTF_MODE_TRIANGLE_FAN:
      for (size_t i = 1; i + 1 < idx.size(); ++i) tri.insert(tri.end(), {idx[i], idx[i + 1], idx[0]});
      break;
    default:
      break;  // points and lines: no triangles
  }
  return tri;
}

struct Drive {
  int node = -1, animation = -1, channel = -1;
};

void put_floats(const std::vector<float> &v) {
  if (!v.empty()) std::fwrite(v.data(), sizeof(float), v.size(), stdout);
}

int run(const tinygltf::Model &m) {
  static_assert(sizeof(float) == 4, "float32 expected");
  {
    const uint16_t probe = 1;
    unsigned char b;
    std::memcpy(&b, &probe, 1);
    if (b != 1) throw DataError("this checker writes host floats and needs a little-endian host");
  }
  std::fputs("tinygltf-check 1\n", stdout);
  size_t records = 0;
  for (size_t mi = 0; mi < m.meshes.size(); ++mi) {
    const tinygltf::Mesh &mesh = m.meshes[mi];
    // Channels that animate the weights of a node instantiating this mesh.
    std::vector<Drive> drives;
    int first_node = -1;
    for (size_t ni = 0; ni < m.nodes.size(); ++ni)
      if (m.nodes[ni].mesh == static_cast<int>(mi) && first_node < 0) first_node = static_cast<int>(ni);
    for (size_t ai = 0; ai < m.animations.size(); ++ai) {
      const tinygltf::Animation &anim = m.animations[ai];
      for (size_t ci = 0; ci < anim.channels.size(); ++ci) {
        const tinygltf::AnimationChannel &ch = anim.channels[ci];
        if (ch.target_path != "weights") continue;
        if (ch.target_node < 0 || static_cast<size_t>(ch.target_node) >= m.nodes.size())
          throw DataError("animation " + std::to_string(ai) + " channel " + std::to_string(ci) +
                          ": target node " + std::to_string(ch.target_node) + " does not exist");
        if (m.nodes[ch.target_node].mesh != static_cast<int>(mi)) continue;
        drives.push_back({ch.target_node, static_cast<int>(ai), static_cast<int>(ci)});
      }
    }
    for (size_t pi = 0; pi < mesh.primitives.size(); ++pi) {
      const tinygltf::Primitive &prim = mesh.primitives[pi];
      const std::string where = "mesh " + std::to_string(mi) + " primitive " + std::to_string(pi);
      auto pos_it = prim.attributes.find("POSITION");
      if (pos_it == prim.attributes.end()) throw DataError(where + ": no POSITION attribute");
      const std::vector<float> base = read_floats(m, pos_it->second, 3, where + " POSITION");
      const size_t V = base.size() / 3;
      const size_t K = prim.targets.size();
      std::vector<std::vector<float>> target(K);
      for (size_t t = 0; t < K; ++t) {
        auto it = prim.targets[t].find("POSITION");
        if (it == prim.targets[t].end()) continue;  // this target moves no positions
        target[t] = read_floats(m, it->second, 3, where + " target " + std::to_string(t) + " POSITION");
        if (target[t].size() != base.size())
          throw DataError(where + " target " + std::to_string(t) + ": " + std::to_string(target[t].size() / 3) +
                          " positions, base has " + std::to_string(V));
      }
      const std::vector<uint32_t> tri = triangles(m, prim, V);

      // (times, weights per frame, interpolation) for each record of this primitive.
      struct Frames {
        Drive drive;
        std::string interpolation;
        std::vector<float> times;
        std::vector<std::vector<float>> weights;
      };
      std::vector<Frames> sets;
      if (drives.empty()) {
        std::vector<float> w(K, 0.0f);
        const std::vector<double> *defaults = nullptr;
        if (first_node >= 0 && !m.nodes[first_node].weights.empty()) defaults = &m.nodes[first_node].weights;
        else if (!mesh.weights.empty()) defaults = &mesh.weights;
        if (defaults) {
          if (defaults->size() != K)
            throw DataError(where + ": " + std::to_string(defaults->size()) + " default weights for " +
                            std::to_string(K) + " targets");
          for (size_t t = 0; t < K; ++t) w[t] = static_cast<float>((*defaults)[t]);
        }
        sets.push_back({Drive{first_node, -1, -1}, "NONE", {0.0f}, {w}});
      }
      for (const Drive &d : drives) {
        const tinygltf::Animation &anim = m.animations[d.animation];
        const tinygltf::AnimationChannel &ch = anim.channels[d.channel];
        const std::string cw = "animation " + std::to_string(d.animation) + " channel " + std::to_string(d.channel);
        if (ch.sampler < 0 || static_cast<size_t>(ch.sampler) >= anim.samplers.size())
          throw DataError(cw + ": sampler " + std::to_string(ch.sampler) + " does not exist");
        const tinygltf::AnimationSampler &s = anim.samplers[ch.sampler];
        const std::vector<float> times = read_floats(m, s.input, 1, cw + " input");
        const std::vector<float> out = read_floats(m, s.output, 1, cw + " output");
        const bool cubic = s.interpolation == "CUBICSPLINE";
        if (!cubic && s.interpolation != "LINEAR" && s.interpolation != "STEP")
          throw DataError(cw + ": unknown interpolation " + s.interpolation);
        const size_t per_key = (cubic ? 3 : 1) * K;
        if (out.size() != times.size() * per_key)
          throw DataError(cw + ": output has " + std::to_string(out.size()) + " values, expected " +
                          std::to_string(times.size()) + " keys x " + std::to_string(per_key));
        Frames f{d, s.interpolation, times, {}};
        f.weights.resize(times.size());
        for (size_t k = 0; k < times.size(); ++k) {
          f.weights[k].resize(K);
          // CUBICSPLINE stores [in-tangents, values, out-tangents] per key: take the values.
          const size_t base_ix = k * per_key + (cubic ? K : 0);
          for (size_t t = 0; t < K; ++t) f.weights[k][t] = out[base_ix + t];
        }
        sets.push_back(std::move(f));
      }

      for (const Frames &f : sets) {
        const size_t F = f.times.size();
        std::printf("primitive mesh=%zu primitive=%zu node=%d animation=%d channel=%d interpolation=%s mode=%d "
                    "targets=%zu frames=%zu vertices=%zu triangles=%zu\n",
                    mi, pi, f.drive.node, f.drive.animation, f.drive.channel, f.interpolation.c_str(), prim.mode, K,
                    F, V, tri.size() / 3);
        put_floats(f.times);
        std::vector<float> frame(base.size());
        for (size_t k = 0; k < F; ++k) {
          frame = base;
          for (size_t t = 0; t < K; ++t) {
            const float w = f.weights[k][t];
            if (w == 0.0f || target[t].empty()) continue;
            const std::vector<float> &d = target[t];
            for (size_t j = 0; j < frame.size(); ++j) frame[j] += w * d[j];
          }
          put_floats(frame);
        }
        if (!tri.empty()) std::fwrite(tri.data(), sizeof(uint32_t), tri.size(), stdout);
        ++records;
      }
    }
  }
  std::printf("end primitives=%zu\n", records);
  return 0;
}

}  // namespace

int main(int argc, char **argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s FILE.glb|FILE.gltf\n", argv[0]);
    return 2;
  }
  const std::string path = argv[1];
  // Pick the loader from the content, not the name: GLB starts with the magic "glTF".
  char magic[4] = {0, 0, 0, 0};
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      std::fprintf(stderr, "tinygltf-check: cannot open %s\n", path.c_str());
      return 1;
    }
    in.read(magic, 4);
  }
  const bool binary = std::memcmp(magic, "glTF", 4) == 0;

  tinygltf::Model model;
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(skip_image, nullptr);
  std::string err, warn;
  const bool ok = binary ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                         : loader.LoadASCIIFromFile(&model, &err, &warn, path);
  if (!warn.empty()) std::fprintf(stderr, "tinygltf warning: %s\n", warn.c_str());
  if (!ok) {
    std::fprintf(stderr, "tinygltf error: %s\n", err.empty() ? "(no message)" : err.c_str());
    return 1;
  }
  try {
    const int rc = run(model);
    if (std::fflush(stdout) != 0) {
      std::fprintf(stderr, "tinygltf-check: write to stdout failed\n");
      return 3;
    }
    return rc;
  } catch (const DataError &e) {
    std::fflush(stdout);
    std::fprintf(stderr, "tinygltf-check: %s\n", e.what());
    return 3;
  } catch (const std::bad_alloc &) {
    std::fprintf(stderr, "tinygltf-check: out of memory\n");
    return 3;
  }
}
