// Reads a BVH file with three.js's BVHLoader (an importer we did not write), plays its
// AnimationClip through an AnimationMixer frame by frame, and prints every joint's world
// position (BVH units, cm) as JSON:
//   {"frames": T, "frame_time": s, "names": [...], "positions": [[[x,y,z], ...], ...]}
// The wrapper root ("Root") is left out. Note: three.js adds position channels to the
// joint's OFFSET (Blender and bvhio replace it), so absolute positions differ by that OFFSET;
// compare positions relative to the joint that carries the position channels.
//
// Usage: node bvh_threejs.mjs FILE.bvh
import { readFileSync } from 'node:fs';
import { AnimationMixer, LoopOnce, Vector3 } from 'three';
import { BVHLoader } from 'three/examples/jsm/loaders/BVHLoader.js';

const path = process.argv[2];
if (!path) {
  console.error('usage: node bvh_threejs.mjs FILE.bvh');
  process.exit(2);
}

// The loader reports syntax problems with console.error and carries on; treat them as fatal.
const origError = console.error;
console.error = (...args) => {
  origError(...args);
  process.exit(1);
};

const text = readFileSync(path, 'utf8');
const result = new BVHLoader().parse(text);
const bones = result.skeleton.bones;
const root = bones[0];

// Frame count and time as the loader read them (the clip's key times are i * frameTime).
const posTrack = result.clip.tracks.find((t) => t.name === root.name + '.position');
const frames = posTrack.times.length;
const frameTime = parseFloat((text.match(/Frame Time:\s*(\S+)/) || [])[1]);

const mixer = new AnimationMixer(root);
const action = mixer.clipAction(result.clip);
action.setLoop(LoopOnce, 1);
action.clampWhenFinished = true; // the last key stays applied instead of resetting
action.play();

const joints = bones.filter((b) => b !== root);
const positions = [];
const w = new Vector3();
for (let i = 0; i < frames; i++) {
  mixer.setTime(posTrack.times[i]);
  root.updateMatrixWorld(true);
  positions.push(joints.map((b) => b.getWorldPosition(w).toArray()));
}

process.stdout.write(
  JSON.stringify({
    frames,
    frame_time: frameTime,
    names: joints.map((b) => b.name),
    positions,
  }),
);
