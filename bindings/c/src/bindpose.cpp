/* bindpose.cpp - BIND chunk: the Draco bind pose and the storage order (spec section 5).
 *
 * Takes the CRC-checked BIND payload and N, M from META; gives the rest positions (float32
 * [N][3], input order), the faces ([M][3]) and the storage order sigma. The only C++ of the
 * library: a shim over Google's Draco decoder (draco::Decoder::DecodeMeshFromBuffer) that
 * catches every exception; the rules of section 5 are applied on plain arrays.
 */
#include "internal.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <vector>

#include <draco/compression/attributes/linear_sequencer.h>
#include <draco/compression/attributes/sequential_attribute_decoders_controller.h>
#include <draco/compression/attributes/sequential_integer_attribute_decoder.h>
#include <draco/compression/attributes/sequential_quantization_attribute_decoder.h>
#include <draco/compression/config/compression_shared.h>
#include <draco/compression/mesh/mesh_edgebreaker_decoder.h>
#include <draco/compression/mesh/mesh_sequential_decoder.h>
#include <draco/compression/point_cloud/point_cloud_decoder.h>
#include <draco/core/varint_decoding.h>
#include <draco/mesh/mesh.h>

namespace {

/* Spec section 5: a bitstream is decodable when Draco 1.5.7 decodes it. Debian's libdraco is
 * 1.5.5, which lacks two checks added in 1.5.7 that a stretchskin BIND (a triangle mesh with a
 * POSITION and a GENERIC attribute) reaches; they are added here, at the points where 1.5.7 makes
 * them (with a newer Draco they are redundant). 1.5.7's other new decoder checks concern the
 * predictors of normals and texture coordinates and point clouds; the sweeps of spec section 5
 * found no outcome they change on a stretchskin bitstream. Its one relaxation (sequential meshes
 * with more points than 3 x faces) is refused by rule 6 for every decoder. */
namespace draco157 {

/* "Check that decoded prediction scheme method type is valid" (SequentialIntegerAttributeDecoder):
 * the first byte an integer-coded attribute reads. */
bool prediction_method_valid(const draco::DecoderBuffer *in) {
    int8_t method;
    draco::DecoderBuffer peek = *in;
    if (!peek.Decode(&method)) return true; /* Draco fails on the short buffer itself */
    return method >= draco::PREDICTION_NONE && method < draco::NUM_PREDICTION_SCHEMES;
}

template <class Base>
struct CheckedValues : Base {
    bool DecodeValues(const std::vector<draco::PointIndex> &ids, draco::DecoderBuffer *in) override {
        return prediction_method_valid(in) && Base::DecodeValues(ids, in);
    }
};

/* The sequential mesh coder's attributes decoder, as Draco builds it, with checked integer and
 * quantized attributes. Debian's package lacks a header that the normals coder needs, so a
 * normals-coded attribute is checked only when it is the decoder's first. */
struct CheckedController : draco::SequentialAttributeDecodersController {
    using draco::SequentialAttributeDecodersController::SequentialAttributeDecodersController;
    bool DecodeAttributes(draco::DecoderBuffer *in) override {
        if (!coders_.empty() && coders_[0] == draco::SEQUENTIAL_ATTRIBUTE_ENCODER_NORMALS &&
            !prediction_method_valid(in))
            return false;
        return draco::SequentialAttributeDecodersController::DecodeAttributes(in);
    }

  protected:
    std::unique_ptr<draco::SequentialAttributeDecoder> CreateSequentialDecoder(uint8_t type) override {
        coders_.push_back(type);
        switch (type) {
        case draco::SEQUENTIAL_ATTRIBUTE_ENCODER_INTEGER:
            return std::unique_ptr<draco::SequentialAttributeDecoder>(
                new CheckedValues<draco::SequentialIntegerAttributeDecoder>());
        case draco::SEQUENTIAL_ATTRIBUTE_ENCODER_QUANTIZATION:
            return std::unique_ptr<draco::SequentialAttributeDecoder>(
                new CheckedValues<draco::SequentialQuantizationAttributeDecoder>());
        default:
            return draco::SequentialAttributeDecodersController::CreateSequentialDecoder(type);
        }
    }

  private:
    std::vector<uint8_t> coders_;
};

struct SequentialDecoder : draco::MeshSequentialDecoder {
  protected:
    bool CreateAttributesDecoder(int32_t id) override {
        return SetAttributesDecoder(id, std::unique_ptr<draco::AttributesDecoder>(new CheckedController(
                                            std::unique_ptr<draco::PointsSequencer>(
                                                new draco::LinearSequencer(point_cloud()->num_points())))));
    }
};

/* The edgebreaker coder builds its attributes decoders inside Draco, so the check is made as each
 * decoder starts, where its first attribute's values begin. Draco's encoder gives every attribute
 * with its own connectivity a decoder of its own (a stretchskin BIND has two, one attribute each);
 * a later attribute of a shared decoder is not reached by this check. */
struct EdgebreakerDecoder : draco::MeshEdgebreakerDecoder {
  protected:
    /* "It is impossible to construct a manifold mesh with these properties": the connectivity's
     * first fields, read as 1.5.7 reads them, before Draco reads them itself. */
    bool DecodeConnectivity() override {
        draco::DecoderBuffer in = *buffer();
        const bool old = bitstream_version() < DRACO_BITSTREAM_VERSION(2, 0);
        auto field = [&](uint32_t *v) { return old ? in.Decode(v) : draco::DecodeVarint(v, &in); };
        uint32_t new_vertices, vertices, faces;
        bool read = (bitstream_version() >= DRACO_BITSTREAM_VERSION(2, 2) || field(&new_vertices)) &&
                    field(&vertices) && field(&faces);
        if (read && faces <= 0xffffffffu / 3 && vertices <= faces * 3) {
            const uint64_t v = vertices;
            if (v * (v - 1) / 2 < 3 * faces / 2) return false;
        }
        return draco::MeshEdgebreakerDecoder::DecodeConnectivity();
    }
    bool CreateAttributesDecoder(int32_t id) override {
        if (!draco::MeshEdgebreakerDecoder::CreateAttributesDecoder(id)) return false;
        data_at_ = buffer()->data_head(); /* after the last one, the decoders' data begin */
        return true;
    }
    bool DecodeAllAttributes() override {
        std::vector<uint8_t> coder;
        if (!first_coders(&coder)) return false;
        for (int i = 0; i < num_attributes_decoders(); i++) {
            auto *d = const_cast<draco::AttributesDecoderInterface *>(attributes_decoder(i));
            if (!d) return false;
            if (coder[i] != draco::SEQUENTIAL_ATTRIBUTE_ENCODER_GENERIC && !prediction_method_valid(buffer()))
                return false;
            if (!d->DecodeAttributes(buffer())) return false;
        }
        return true;
    }

  private:
    const char *data_at_ = nullptr;

    /* The coder of each decoder's first attribute, from the decoders' data that Draco has just
     * read (AttributesDecoder::DecodeAttributesDecoderData, then one coder byte per attribute). */
    bool first_coders(std::vector<uint8_t> *coder) {
        if (!data_at_) return false;
        draco::DecoderBuffer in;
        in.Init(data_at_, (size_t)(buffer()->data_head() - data_at_));
        const uint16_t version = bitstream_version();
        for (int i = 0; i < num_attributes_decoders(); i++) {
            uint32_t count;
            if (!(version < DRACO_BITSTREAM_VERSION(2, 0) ? in.Decode(&count) : draco::DecodeVarint(&count, &in)))
                return false;
            if (count == 0 || (int64_t)count != attributes_decoder(i)->GetNumAttributes()) return false;
            for (uint32_t j = 0; j < count; j++) {
                uint8_t descriptor[4];
                uint16_t id16;
                uint32_t id;
                if (!in.Decode(descriptor, sizeof descriptor) ||
                    !(version < DRACO_BITSTREAM_VERSION(1, 3) ? in.Decode(&id16) : draco::DecodeVarint(&id, &in)))
                    return false;
            }
            uint8_t first = 0;
            for (uint32_t j = 0; j < count; j++) {
                uint8_t c;
                if (!in.Decode(&c)) return false;
                if (j == 0) first = c;
            }
            coder->push_back(first);
        }
        return true;
    }
};

/* draco::Decoder::DecodeMeshFromBuffer with the checked decoders. */
bool decode_mesh(draco::DecoderBuffer *in, draco::Mesh *mesh) {
    draco::DecoderBuffer head = *in;
    draco::DracoHeader header;
    if (!draco::PointCloudDecoder::DecodeHeader(&head, &header).ok()) return false;
    if (header.encoder_type != draco::TRIANGULAR_MESH) return false;
    std::unique_ptr<draco::MeshDecoder> decoder;
    if (header.encoder_method == draco::MESH_SEQUENTIAL_ENCODING) decoder.reset(new SequentialDecoder());
    else if (header.encoder_method == draco::MESH_EDGEBREAKER_ENCODING) decoder.reset(new EdgebreakerDecoder());
    else return false;
    draco::DecoderOptions options;
    return decoder->Decode(options, in, mesh).ok();
}

}  // namespace draco157

struct DracoMesh {
    uint32_t points = 0;        /* P */
    uint32_t triangles = 0;     /* T */
    float *pos = nullptr;       /* [P][3] */
    uint32_t *src = nullptr;    /* [P] */
    uint32_t *tri = nullptr;    /* [T][3] point indices */
    ~DracoMesh() {
        std::free(pos);
        std::free(src);
        std::free(tri);
    }
};

/* Decodes the bitstream; returns an error message or nullptr. */
const char *draco_decode(const uint8_t *data, size_t size, DracoMesh *out) {
    try {
        draco::DecoderBuffer buffer;
        buffer.Init(reinterpret_cast<const char *>(data), size);
        std::unique_ptr<draco::Mesh> mesh(new draco::Mesh());
        if (!draco157::decode_mesh(&buffer, mesh.get())) return "the Draco bitstream does not decode as a mesh";
        /* "exactly one attribute of type POSITION ... and exactly one attribute of type
         * GENERIC with 1 component of data type UINT32" */
        const draco::PointAttribute *pos = nullptr, *gen = nullptr;
        int npos = 0, ngen = 0;
        for (int i = 0; i < mesh->num_attributes(); i++) {
            const draco::PointAttribute *att = mesh->attribute(i);
            if (!att) continue;
            if (att->attribute_type() == draco::GeometryAttribute::POSITION) { pos = att; npos++; }
            if (att->attribute_type() == draco::GeometryAttribute::GENERIC) { gen = att; ngen++; }
        }
        if (npos != 1 || ngen != 1) return "expected one POSITION and one GENERIC attribute";
        if (pos->num_components() != 3) return "the POSITION attribute must have 3 components";
        if (gen->num_components() != 1 || gen->data_type() != draco::DT_UINT32)
            return "the GENERIC attribute must be 1 component of UINT32";
        uint64_t points = mesh->num_points();
        uint64_t tris = mesh->num_faces();
        if (points > 0xffffffffu || tris > 0xffffffffu / 3) return "the Draco mesh is too large";
        out->points = (uint32_t)points;
        out->triangles = (uint32_t)tris;
        out->pos = (float *)std::malloc(points ? points * 12 : 1);
        out->src = (uint32_t *)std::malloc(points ? points * 4 : 1);
        out->tri = (uint32_t *)std::malloc(tris ? tris * 12 : 1);
        if (!out->pos || !out->src || !out->tri) throw std::bad_alloc();
        for (uint32_t p = 0; p < points; p++) {
            draco::AttributeValueIndex vp = pos->mapped_index(draco::PointIndex(p));
            draco::AttributeValueIndex vg = gen->mapped_index(draco::PointIndex(p));
            if (vp.value() >= pos->size() || vg.value() >= gen->size()) return "a Draco point has no attribute value";
            float xyz[3];
            uint32_t s;
            if (!pos->ConvertValue<float>(vp, 3, xyz)) return "a Draco position does not convert to float32";
            if (!gen->ConvertValue<uint32_t>(vg, 1, &s)) return "a Draco source index does not convert";
            std::memcpy(out->pos + 3 * (size_t)p, xyz, sizeof xyz);
            out->src[p] = s;
        }
        /* rule 6: "every Draco point MUST be a corner of at least one triangle" */
        std::vector<uint8_t> used(points);
        for (uint32_t t = 0; t < tris; t++) {
            const draco::Mesh::Face &face = mesh->face(draco::FaceIndex(t));
            for (int c = 0; c < 3; c++) {
                uint32_t v = face[c].value();
                if (v >= points) return "a Draco triangle names a point that does not exist";
                out->tri[3 * (size_t)t + c] = v;
                used[v] = 1;
            }
        }
        for (uint64_t p = 0; p < points; p++)
            if (!used[p]) return "a Draco point is a corner of no triangle";
        return nullptr;
    } catch (const std::bad_alloc &) {
        return "out of memory while decoding Draco";
    } catch (...) {
        return "the Draco library failed";
    }
}

/* The payload's framing: Draco_Size (*d) and Loose_Count (*loose) against the payload length. */
int bind_framing(ssk_archive *a, const uint8_t *p, size_t n, int64_t off, uint32_t *d, uint32_t *loose) {
    if (n < SSK_BIND_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "BIND: expected at least %u bytes, the payload has %zu",
                         SSK_BIND_HEAD, n);
    /* Draco_Size: "D, at most Length - 8" */
    *d = ssk__u32(p);
    if (*d > n - SSK_BIND_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "BIND: Draco_Size %u exceeds the %zu bytes available", *d,
                         n - SSK_BIND_HEAD);
    /* "The payload length MUST be exactly 8 + D + 16 L" */
    const int64_t loose_at = SSK_BIND_DRACO_AT + (int64_t)*d;      /* Loose_Count follows the bitstream */
    *loose = ssk__u32(p + loose_at);
    if (*loose > (n - SSK_BIND_HEAD - *d) / SSK_LOOSE_RECORD ||
        n != SSK_BIND_HEAD + (uint64_t)*d + SSK_LOOSE_RECORD * (uint64_t)*loose)
        return ssk__fail(a, SSK_ERR_CORRUPT, off + loose_at,
                         "BIND: expected a payload of %u + %u + %u x %u bytes, found %zu", SSK_BIND_HEAD, *d,
                         SSK_LOOSE_RECORD, *loose, n);
    return SSK_OK;
}

/* Rules 2-4: the rest positions and sigma from the Draco points, then the loose records (at
 * file offset rec_off); seen[v] marks the vertices that have a position. */
int rest_positions(ssk_archive *a, const DracoMesh &mesh, const uint8_t *rec, uint32_t loose, int64_t off,
                   int64_t rec_off, uint8_t *seen) {
    const uint32_t nv = a->n;
    /* 2. the rest position of vertex src[d] is P[d] for the smallest d with that source index;
     * sigma lists vertices in order of first appearance among src, then the loose indices */
    uint32_t ns = 0;
    for (uint32_t i = 0; i < mesh.points; i++) {
        uint32_t v = mesh.src[i];
        if (seen[v]) continue;
        seen[v] = 1;
        memcpy(a->rest + 3 * (size_t)v, mesh.pos + 3 * (size_t)i, 12);
        a->sigma[ns++] = v;
    }
    /* 3. each loose record gives the rest position of vertex Index; Index MUST be < N and MUST NOT
     * be the source index of a Draco point or of an earlier loose record */
    for (uint32_t i = 0; i < loose; i++) {
        const uint8_t *r = rec + SSK_LOOSE_RECORD * (size_t)i;
        uint32_t v = ssk__u32(r);
        if (v >= nv || seen[v])
            return ssk__fail(a, SSK_ERR_BIND_POSE, rec_off + SSK_LOOSE_RECORD * (int64_t)i,
                             v >= nv ? "BIND: loose index %u is not < %u"
                                     : "BIND: loose index %u repeats a vertex that already has a position",
                             v, nv);
        seen[v] = 1;
        for (int c = 0; c < 3; c++) a->rest[3 * (size_t)v + c] = ssk__f32(r + SSK_LOOSE_XYZ_AT + 4 * c);
        a->sigma[ns++] = v;
    }
    /* 4. every vertex 0 <= i < N MUST have received a position */
    if (ns != nv) {
        uint32_t missing = 0;
        while (missing < nv && seen[missing]) missing++;
        return ssk__fail(a, SSK_ERR_BIND_POSE, off, "BIND: vertex %u (of %u) receives no position; %u are missing",
                         missing, nv, nv - ns);
    }
    return SSK_OK;
}

}  // namespace

extern "C" int ssk__parse_bind(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    const int64_t off = (int64_t)offset;
    uint32_t d = 0, loose = 0;
    int rc = bind_framing(a, p, n, off, &d, &loose);
    if (rc) return rc;
    DracoMesh mesh;
    const char *why = draco_decode(p + SSK_BIND_DRACO_AT, d, &mesh);
    if (why) return ssk__fail(a, SSK_ERR_BIND_POSE, off + SSK_BIND_DRACO_AT, "BIND: %s", why);
    const uint32_t nv = a->n;
    /* 1. every src[d] MUST be < N */
    for (uint32_t i = 0; i < mesh.points; i++)
        if (mesh.src[i] >= nv)
            return ssk__fail(a, SSK_ERR_BIND_POSE, off + SSK_BIND_DRACO_AT,
                             "BIND: Draco point %u has source index %u, expected < %u", i, mesh.src[i], nv);
    /* 4. (early) every vertex needs a position: N <= P + L, checked before allocating by N */
    if ((uint64_t)mesh.points + loose < nv)
        return ssk__fail(a, SSK_ERR_BIND_POSE, off,
                         "BIND: %u Draco points and %u loose records cannot give %u vertices", mesh.points, loose, nv);
    /* 5. (early) the number of faces MUST equal M: checked before allocating by M */
    int face_count_ok = mesh.triangles == a->m;
    a->rest = (float *)calloc((size_t)nv * 3, sizeof(float));
    a->sigma = (uint32_t *)malloc((size_t)nv * sizeof(uint32_t));
    uint8_t *seen = (uint8_t *)calloc(nv, 1);
    if (!a->rest || !a->sigma || !seen) {
        free(seen);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "BIND: cannot allocate %u vertices", nv);
    }
    rc = rest_positions(a, mesh, p + SSK_BIND_HEAD + d, loose, off, off + SSK_BIND_HEAD + d, seen);
    free(seen);
    if (rc) return rc;
    /* "every coordinate MUST be finite and at most 2^48 in magnitude" (false for NaN too) */
    for (size_t i = 0; i < (size_t)nv * 3; i++)
        if (!(std::fabs(a->rest[i]) <= (float)SSK_COORD_BOUND))
            return ssk__fail(a, SSK_ERR_BIND_POSE, off,
                             "BIND: the rest position of vertex %zu is not finite or beyond 2^48 in magnitude", i / 3);
    /* 5. the faces are (src[a], src[b], src[c]) for every Draco triangle, in Draco's order */
    if (!face_count_ok)
        return ssk__fail(a, SSK_ERR_BIND_POSE, off + SSK_BIND_DRACO_AT,
                         "BIND: expected %u faces (META), the Draco mesh has %u", a->m, mesh.triangles);
    a->faces = (uint32_t *)malloc((size_t)a->m * 12);
    if (!a->faces) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "BIND: cannot allocate %u faces", a->m);
    for (size_t i = 0; i < (size_t)a->m * 3; i++) a->faces[i] = mesh.src[mesh.tri[i]];
    return SSK_OK;
}
