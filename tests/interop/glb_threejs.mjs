// Reads a GLB with three.js's GLTFLoader (an importer we did not write), plays its first
// animation through an AnimationMixer and prints, as JSON, every bone's world position
// (metres) at the given frames (the animation's own key times):
//   {"keys": K, "duration": s, "times": [...], "names": [...], "positions": [[[x,y,z], ...], ...],
//    "skinned_meshes": n, "vertices": v, "extras": {...}, "generator": "..."}
//
// Usage: node glb_threejs.mjs FILE.glb FRAME[,FRAME...]
import { readFileSync } from 'node:fs';
import { AnimationMixer, LoopOnce, Vector3 } from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const [path, frameList] = process.argv.slice(2);
if (!path || !frameList) {
  console.error('usage: node glb_threejs.mjs FILE.glb FRAME[,FRAME...]');
  process.exit(2);
}
const frames = frameList.split(',').map((s) => parseInt(s, 10));

const data = readFileSync(path);
const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buffer, '', resolve, reject));

const clip = gltf.animations[0];
const times = clip.tracks[0].times;
for (const t of clip.tracks)
  if (t.times.length !== times.length) throw new Error('track ' + t.name + ' has other key times');

const bones = [];
let skinned = 0;
let vertices = 0;
gltf.scene.traverse((o) => {
  if (o.isBone) bones.push(o);
  if (o.isSkinnedMesh) {
    skinned++;
    vertices += o.geometry.attributes.position.count;
  }
});

const mixer = new AnimationMixer(gltf.scene);
const action = mixer.clipAction(clip);
action.setLoop(LoopOnce, 1);
action.clampWhenFinished = true; // the last key stays applied
action.play();

const w = new Vector3();
const positions = [];
for (const f of frames) {
  if (!(f >= 0 && f < times.length)) throw new Error('frame ' + f + ' outside the animation');
  mixer.setTime(times[f]);
  gltf.scene.updateMatrixWorld(true);
  positions.push(bones.map((b) => b.getWorldPosition(w).toArray()));
}

process.stdout.write(
  JSON.stringify({
    keys: times.length,
    duration: clip.duration,
    times: frames.map((f) => times[f]),
    names: bones.map((b) => b.name),
    positions,
    skinned_meshes: skinned,
    vertices,
    extras: gltf.asset.extras || null,
    generator: gltf.asset.generator,
  }),
);
