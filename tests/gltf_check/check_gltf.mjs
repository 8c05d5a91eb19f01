// Checks treecage's animated glTF exports with real clients, in Node without a GPU:
//   1. the Khronos glTF-Validator: 0 errors and 0 warnings;
//   2. three.js: GLTFLoader loads the file, AnimationMixer plays its animation, and the mesh's
//      morphed vertex positions (Mesh.getVertexPosition, what the GPU computes) match the
//      engine's positions at every sample time within the case's tolerance. Also: the static
//      pose is the rest tree, every morph weight lies in [0, 1], the named nodes are there.
//
// Usage: node check_gltf.mjs --modules <node_modules folder> <manifest.json>
// The manifest (written by gltf_check_cases) lists cases:
//   { "name", "file" (.glb or .gltf), "tolerance" [m], "vertices", "targets",
//     "nodes": [names that must exist], "normals": whether the targets have NORMAL deltas,
//     "expected": <float32 file: samples × vertices × 3>,
//     "samples": [ { "time": seconds, or null for the static pose } ] }
// Exits 1 on any failure, printing what failed.

import { readFileSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { pathToFileURL } from 'node:url';

function usage(message) {
    console.error(`check_gltf: ${message}`);
    console.error('usage: node check_gltf.mjs --modules <node_modules folder> <manifest.json>');
    process.exit(2);
}

const args = process.argv.slice(2);
const at = args.indexOf('--modules');
if (at < 0 || at + 1 >= args.length) usage('--modules is required');
const modules = resolve(args[at + 1]);
args.splice(at, 2);
if (args.length !== 1) usage('give one manifest');
const manifestPath = resolve(args[0]);

async function load(relative) {
    try {
        return await import(pathToFileURL(join(modules, relative)).href);
    } catch (error) {
        usage(`cannot load ${relative} from ${modules} (did the npm install fixture run?): ${error.message}`);
    }
}
// three.js's FileLoader (external .bin files) reports progress with the browser's
// ProgressEvent, which Node 20 does not have.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
    constructor(type, init = {}) {
        super(type);
        this.lengthComputable = init.lengthComputable ?? false;
        this.loaded = init.loaded ?? 0;
        this.total = init.total ?? 0;
    }
};
const validator = await load('gltf-validator/index.js');
const THREE = await load('three/build/three.module.js');
const { GLTFLoader } = await load('three/examples/jsm/loaders/GLTFLoader.js');

const manifest = JSON.parse(readFileSync(manifestPath, 'utf8'));
const failures = [];
const fail = (name, what) => {
    failures.push(`${name}: ${what}`);
    console.log(`  FAIL ${what}`);
};

function arrayBufferOf(buffer) {
    return buffer.buffer.slice(buffer.byteOffset, buffer.byteOffset + buffer.byteLength);
}

async function validate(entry, bytes) {
    const folder = dirname(entry.file);
    const report = await validator.validateBytes(new Uint8Array(bytes), {
        uri: entry.file,
        maxIssues: 0,
        externalResourceFunction: (uri) =>
            Promise.resolve(new Uint8Array(readFileSync(resolve(folder, decodeURIComponent(uri))))),
    });
    const issues = report.issues;
    for (const message of issues.messages)
        if (message.severity <= 1)
            console.log(`    ${message.severity === 0 ? 'error' : 'warning'} ${message.code}: ${message.message} (${message.pointer ?? ''})`);
    console.log(`  validator ${report.validatorVersion}: ${issues.numErrors} errors, ${issues.numWarnings} warnings, ` +
        `${issues.numInfos} infos, ${issues.numHints} hints`);
    if (issues.numErrors !== 0 || issues.numWarnings !== 0)
        fail(entry.name, `validator: ${issues.numErrors} errors and ${issues.numWarnings} warnings`);
}

function parse(entry, bytes) {
    const folder = dirname(entry.file);
    const manager = new THREE.LoadingManager();
    // Node's fetch reads no file: URLs; hand external buffers over as data: URLs.
    manager.setURLModifier((url) => {
        if (url.startsWith('data:')) return url;
        const file = resolve(folder, decodeURIComponent(url.replace(/^.*[\\/]/, '')));
        return `data:application/octet-stream;base64,${readFileSync(file).toString('base64')}`;
    });
    const loader = new GLTFLoader(manager);
    const data = entry.file.endsWith('.gltf') ? bytes.toString('utf8') : arrayBufferOf(bytes);
    return new Promise((done, failed) => loader.parse(data, '', done, failed));
}

function morphedPositions(meshes, vertices) {
    const out = new Float64Array(3 * vertices);
    const mesh = meshes[0];
    mesh.updateMatrixWorld(true);
    const v = new THREE.Vector3();
    for (let i = 0; i < vertices; ++i) {
        mesh.getVertexPosition(i, v);
        v.applyMatrix4(mesh.matrixWorld);
        out[3 * i] = v.x;
        out[3 * i + 1] = v.y;
        out[3 * i + 2] = v.z;
    }
    return out;
}

async function check(entry) {
    console.log(`${entry.name}: ${entry.file}`);
    const bytes = readFileSync(entry.file);
    await validate(entry, bytes);

    const gltf = await parse(entry, bytes);
    const meshes = [];
    gltf.scene.traverse((object) => {
        if (object.isMesh && object.morphTargetInfluences) meshes.push(object);
    });
    if (meshes.length === 0) return fail(entry.name, 'three.js found no mesh with morph targets');
    const geometry = meshes[0].geometry;
    const count = geometry.attributes.position.count;
    if (count !== entry.vertices) return fail(entry.name, `${count} vertices, expected ${entry.vertices}`);
    const targets = geometry.morphAttributes.position.length;
    if (targets !== entry.targets) fail(entry.name, `${targets} morph targets, expected ${entry.targets}`);
    const normalTargets = geometry.morphAttributes.normal ? geometry.morphAttributes.normal.length : 0;
    if (normalTargets !== (entry.normals === false ? 0 : targets))
        fail(entry.name, `${normalTargets} NORMAL deltas for ${targets} targets (normals: ${entry.normals !== false})`);
    for (const name of entry.nodes)
        if (!gltf.scene.getObjectByName(name)) fail(entry.name, `no node named '${name}'`);
    if (gltf.animations.length !== 1) return fail(entry.name, `${gltf.animations.length} animations, expected 1`);
    const clip = gltf.animations[0];
    for (const track of clip.tracks) {
        let lowest = Infinity, highest = -Infinity;
        for (const w of track.values) {
            lowest = Math.min(lowest, w);
            highest = Math.max(highest, w);
        }
        if (lowest < 0 || highest > 1) fail(entry.name, `track ${track.name}: weights in [${lowest}, ${highest}], not [0, 1]`);
    }

    const expected = new Float32Array(arrayBufferOf(readFileSync(entry.expected)));
    if (expected.length !== entry.samples.length * 3 * entry.vertices)
        return fail(entry.name, `expected data has ${expected.length} floats`);
    const mixer = new THREE.AnimationMixer(gltf.scene);
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    let worst = 0;
    let started = false;
    for (let s = 0; s < entry.samples.length; ++s) {
        const time = entry.samples[s].time;
        if (time !== null) {
            if (!started) {
                action.play();
                started = true;
            }
            mixer.setTime(time);
        } else if (started) {
            return fail(entry.name, 'the static pose must be the first sample');
        }
        const influences = meshes[0].morphTargetInfluences;
        for (const other of meshes)
            if (other.morphTargetInfluences.some((w, i) => w !== influences[i]))
                fail(entry.name, `t = ${time}: the primitives' weights differ`);
        const got = morphedPositions(meshes, entry.vertices);
        let sampleWorst = 0;
        const base = s * 3 * entry.vertices;
        for (let i = 0; i < entry.vertices; ++i) {
            const dx = got[3 * i] - expected[base + 3 * i];
            const dy = got[3 * i + 1] - expected[base + 3 * i + 1];
            const dz = got[3 * i + 2] - expected[base + 3 * i + 2];
            sampleWorst = Math.max(sampleWorst, Math.sqrt(dx * dx + dy * dy + dz * dz));
        }
        worst = Math.max(worst, sampleWorst);
        if (!(sampleWorst <= entry.tolerance))
            fail(entry.name, `t = ${time === null ? 'static' : time.toFixed(4)} s: three.js is ${sampleWorst.toExponential(3)} m from the engine, tolerance ${entry.tolerance.toExponential(3)} m`);
    }
    console.log(`  three.js ${THREE.REVISION}: ${targets} targets, ${entry.samples.length} samples, ` +
        `largest distance to the engine ${worst.toExponential(3)} m (tolerance ${entry.tolerance.toExponential(3)} m)`);
}

for (const entry of manifest.cases) {
    try {
        await check(entry);
    } catch (error) {
        fail(entry.name, `exception: ${error.stack ?? error}`);
    }
}
if (failures.length > 0) {
    console.log(`\n${failures.length} failures:`);
    for (const failure of failures) console.log(`  ${failure}`);
    process.exit(1);
}
console.log(`\nall ${manifest.cases.length} exports pass the validator and play in three.js`);
