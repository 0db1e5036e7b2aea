// Skinned vertex positions of a .glb as three.js plays it; used by tests/test_gltf.py.
//
//   node tests/gltf/three_skin.mjs IN.glb OUT.f32 TIME [TIME ...]
//
// Loads IN.glb with three.js's GLTFLoader (Draco through the draco3d package, the same decoder
// three's DRACOLoader runs in a worker), plays its first animation with an AnimationMixer set to
// each TIME (seconds), and writes the world position of every vertex of the skinned mesh
// (SkinnedMesh.getVertexPosition, three's CPU version of its skinning shader, then matrixWorld)
// as little-endian float32 [times, vertices, 3] to OUT.f32. Prints {"vertices", "times"} as JSON.
import fs from "node:fs";
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import draco3d from "draco3d";

const TYPES = { Float32Array, Int8Array, Int16Array, Int32Array, Uint8Array, Uint16Array, Uint32Array };

/** The part of three's DRACOLoader that GLTFLoader calls, decoding in this thread. */
class NodeDracoLoader {
  constructor(module) { this.d = module; }
  preload() { return this; }
  decodeDracoFile(buffer, callback, attributeIDs, attributeTypes, _colorSpace, onError) {
    const d = this.d;
    const decoder = new d.Decoder();
    const mesh = new d.Mesh();
    try {
      const bytes = new Int8Array(buffer);
      const status = decoder.DecodeArrayToMesh(bytes, bytes.byteLength, mesh);
      if (!status.ok() || mesh.ptr === 0) throw new Error(`Draco decoding failed: ${status.error_msg()}`);
      const geometry = new THREE.BufferGeometry();
      const count = mesh.num_faces() * 3;
      let ptr = d._malloc(count * 4);
      decoder.GetTrianglesUInt32Array(mesh, count * 4, ptr);
      geometry.setIndex(new THREE.BufferAttribute(new Uint32Array(d.HEAPF32.buffer, ptr, count).slice(), 1));
      d._free(ptr);
      for (const name in attributeIDs) {
        const Type = TYPES[attributeTypes[name]];
        const dt = { Float32Array: d.DT_FLOAT32, Int8Array: d.DT_INT8, Int16Array: d.DT_INT16, Int32Array: d.DT_INT32,
                     Uint8Array: d.DT_UINT8, Uint16Array: d.DT_UINT16, Uint32Array: d.DT_UINT32 }[attributeTypes[name]];
        const att = decoder.GetAttributeByUniqueId(mesh, attributeIDs[name]);
        const n = mesh.num_points() * att.num_components();
        ptr = d._malloc(n * Type.BYTES_PER_ELEMENT);
        decoder.GetAttributeDataArrayForAllPoints(mesh, att, dt, n * Type.BYTES_PER_ELEMENT, ptr);
        geometry.setAttribute(name, new THREE.BufferAttribute(new Type(d.HEAPF32.buffer, ptr, n).slice(), att.num_components()));
        d._free(ptr);
      }
      callback(geometry);
    } catch (e) {
      onError(e);
    } finally {
      d.destroy(mesh);
      d.destroy(decoder);
    }
  }
}

async function main([input, output, ...timeArgs]) {
  if (!input || !output || timeArgs.length === 0) {
    console.error("usage: node tests/gltf/three_skin.mjs IN.glb OUT.f32 TIME [TIME ...]");
    return 2;
  }
  const loader = new GLTFLoader();
  loader.setDRACOLoader(new NodeDracoLoader(await draco3d.createDecoderModule({})));
  const file = fs.readFileSync(input);
  const gltf = await loader.parseAsync(file.buffer.slice(file.byteOffset, file.byteOffset + file.byteLength), "");
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) mesh = o; });
  if (!mesh) throw new Error(`${input}: no skinned mesh`);
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(gltf.animations[0]);
  action.setLoop(THREE.LoopOnce, 1);   // the default repeat would wrap the last frame's time to 0
  action.clampWhenFinished = true;
  action.play();
  const n = mesh.geometry.attributes.position.count;
  const out = new Float32Array(timeArgs.length * n * 3);
  const v = new THREE.Vector3();
  timeArgs.forEach((arg, k) => {
    mixer.setTime(Number(arg));
    gltf.scene.updateMatrixWorld(true);
    for (let i = 0; i < n; i++) {
      mesh.getVertexPosition(i, v).applyMatrix4(mesh.matrixWorld);
      out[3 * (k * n + i)] = v.x; out[3 * (k * n + i) + 1] = v.y; out[3 * (k * n + i) + 2] = v.z;
    }
  });
  fs.writeFileSync(output, Buffer.from(out.buffer));
  console.log(JSON.stringify({ vertices: n, times: timeArgs.map(Number) }));
  return 0;
}

main(process.argv.slice(2)).then((rc) => process.exit(rc), (e) => {
  console.error(`three_skin.mjs: ${e && e.stack ? e.stack : e}`);
  process.exit(1);
});
