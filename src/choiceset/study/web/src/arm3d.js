// The 3-D view of the Franka Panda arm tasks: three.js and urdf-loader (from npm, bundled by
// esbuild into static/vendor/arm3d.js at build time; nothing from a CDN). The robot is
// PyBullet's bundled panda.urdf with its meshes, served by the kit under /robot/franka_panda/;
// its seven joints follow the states' q (states[0:7], the task's own kinematics, parsed from
// the same URDF), so a replay animates the robot's joint path. The table, the context's objects
// (bin and post, tower, goal) and the tool's path are drawn in the world frame (z up).
//
// It registers itself as the renderer "arm-3d" (window.Renderers, renderers.js): a renderer
// draws into the page's 2-D canvas, so this one renders with one shared WebGL renderer off
// screen and copies the picture into the canvas, then writes the labels over it.
import * as THREE from "three";
import { OBJLoader } from "three/examples/jsm/loaders/OBJLoader.js";
import URDFLoader from "urdf-loader";

const URDF = "/robot/franka_panda/panda.urdf";
const JOINTS = ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4", "panda_joint5", "panda_joint6", "panda_joint7"];

let gl = null; // one WebGL renderer for every canvas of the page
let robot = null, loading = null;
const pending = new Set(); // canvases to draw again once the robot has loaded
const status = { loaded: false, error: null, meshes: 0, draw_ms: null };

function renderer() {
  if (!gl) {
    const canvas = document.createElement("canvas");
    gl = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    gl.setPixelRatio(1);
  }
  return gl;
}

function loadRobot() {
  if (loading) return loading;
  loading = new Promise((resolve) => {
    const manager = new THREE.LoadingManager();
    const loader = new URDFLoader(manager);
    loader.packages = "/robot/franka_panda";
    const material = new THREE.MeshStandardMaterial({ color: 0xf2f2f2, roughness: 0.6, metalness: 0.1 });
    loader.loadMeshCb = (path, mgr, urdfMaterial, done) => {
      new OBJLoader(mgr).load(path, (obj) => {
        obj.traverse((c) => { if (c.isMesh) { c.material = material; status.meshes += 1; } });
        done(obj);
      }, undefined, (err) => { status.error = String(err); done(null, err); });
    };
    let model = null;
    manager.onLoad = () => {
      robot = model; status.loaded = true; resolve(robot);
      for (const redraw of pending) redraw();
      pending.clear();
    };
    loader.load(URDF, (m) => { model = m; }, undefined, (err) => { status.error = String(err); resolve(null); });
  });
  return loading;
}

function color(c) { return new THREE.Color(c); }

// Materials are made once per look and kept: a disposed material's shader is compiled again
// the next frame, which software WebGL pays dearly for.
const materials = new Map();
function material(kind, c, opacity) {
  const key = `${kind}|${c}|${opacity}`;
  if (!materials.has(key)) {
    const o = { color: color(c) };
    if (opacity !== undefined) Object.assign(o, { transparent: true, opacity });
    materials.set(key, kind === "basic" ? new THREE.MeshBasicMaterial(o)
      : kind === "line" ? new THREE.LineBasicMaterial(o)
        : kind === "dashed" ? new THREE.LineDashedMaterial({ ...o, dashSize: 0.015, gapSize: 0.01 })
          : new THREE.MeshStandardMaterial({ ...o, roughness: 0.8, metalness: 0.05 }));
  }
  return materials.get(key);
}

function objects3d(scene) {
  const group = new THREE.Group();
  const table = new THREE.Mesh(new THREE.BoxGeometry(1.6, 1.4, 0.04), material("standard", "#c8a97e"));
  table.position.set(0.45, 0.0, -0.02);
  group.add(table);
  for (const o of scene.objects3d || []) {
    let mesh = null;
    const mat = material("standard", o.color, o.opacity);
    if (o.shape === "box") mesh = new THREE.Mesh(new THREE.BoxGeometry(...o.size), mat);
    else if (o.shape === "cylinder") {
      mesh = new THREE.Mesh(new THREE.CylinderGeometry(o.r, o.r, o.h, 32), mat);
      mesh.rotation.x = Math.PI / 2; // three's cylinders stand along y; the world's up is z
    } else if (o.shape === "sphere") mesh = new THREE.Mesh(new THREE.SphereGeometry(o.r, 24, 16), mat);
    if (!mesh) continue;
    mesh.position.set(...o.at);
    group.add(mesh);
  }
  return group;
}

function line(points, c, dashed) {
  const geo = new THREE.BufferGeometry().setFromPoints(points.map((p) => new THREE.Vector3(...p)));
  const l = new THREE.Line(geo, material(dashed ? "dashed" : "line", c));
  if (dashed) l.computeLineDistances();
  return l;
}

function tube(points, c) {
  if (points.length < 2) return null;
  const curve = new THREE.CatmullRomCurve3(points.map((p) => new THREE.Vector3(...p)));
  return new THREE.Mesh(new THREE.TubeGeometry(curve, Math.max(8, points.length * 2), 0.006, 8), material("basic", c));
}

function camera(scene, aspect) {
  const cam = new THREE.PerspectiveCamera(45, aspect, 0.05, 20);
  cam.up.set(0, 0, 1);
  // Where a participant would stand: the stick's right moves the tool to the right on screen
  // and its up away from them (top tasks: x right, y away) or up (Coupling: y right, z up).
  const side = scene.view === "side";
  const target = side ? new THREE.Vector3(0.3, 0.1, 0.3) : new THREE.Vector3(0.4, 0.05, 0.15);
  const eye = side ? new THREE.Vector3(2.1, 0.1, 0.75) : new THREE.Vector3(0.4, -1.35, 1.25);
  cam.position.copy(eye);
  cam.lookAt(target);
  return cam;
}

function draw(ctx, scene, layers) {
  const t0 = performance.now();
  const W = ctx.canvas.width, H = ctx.canvas.height;
  const r = renderer();
  r.setSize(W, H, false);
  const world = new THREE.Scene();
  world.background = new THREE.Color(0xf4f7fb);
  world.add(new THREE.HemisphereLight(0xffffff, 0x888888, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.4);
  sun.position.set(1, -1, 2);
  world.add(sun);
  world.add(objects3d(scene));
  world.add(line(scene.rest.path, "#999", true));
  let last = null;
  for (const L of layers) {
    if (!L.states || !L.states.length) continue;
    const n = L.states.length;
    const path = (L.path || L.states.map((x) => x.slice(7, 10))).slice(0, n);
    const t = tube(path, L.color || "#1f77b4");
    if (t) world.add(t);
    if (L.tip) world.add(line(L.tip.slice(0, n), "#6b4f2a", true));
    last = { L, n, path };
  }
  const q = last ? last.L.states[last.n - 1].slice(0, 7) : scene.start.slice(0, 7);
  if (robot) {
    JOINTS.forEach((name, i) => robot.setJointValue(name, q[i]));
    world.add(robot);
  } else {
    pending.add(() => { if (ctx.canvas.isConnected) draw(ctx, scene, layers); });
    loadRobot();
  }
  if (last) { // the held object at the tool: the trash (Constraint) or the cup (Coupling)
    const p = last.path[last.n - 1], x = last.L.states[last.n - 1];
    const ax = new THREE.Vector3(x[10], x[11], x[12]);
    if (scene.arm === "coupling") {
      const cup = new THREE.Mesh(new THREE.CylinderGeometry(0.035, 0.03, 0.09, 24), material("standard", "#c0392b")); // a red mug, apart from the white robot
      cup.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), ax.clone().negate());
      cup.position.set(p[0], p[1], p[2]).addScaledVector(ax, -0.045); // from the grasp point to its rim (cup_top)
      world.add(cup);
    }
    if (last.L.tip) {
      const tip = last.L.tip[last.n - 1];
      world.add(line([p, tip], "#6b4f2a"));
      const ball = new THREE.Mesh(new THREE.SphereGeometry(0.015, 12, 8), material("standard", "#6b4f2a"));
      ball.position.set(...tip);
      world.add(ball);
    }
  }
  r.render(world, camera(scene, W / H));
  if (robot) world.remove(robot); // the one robot model is shared between the canvases' scenes
  world.traverse((o) => { if (o.geometry) o.geometry.dispose(); }); // made for this frame
  ctx.clearRect(0, 0, W, H);
  ctx.drawImage(r.domElement, 0, 0, W, H);
  ctx.fillStyle = "#222"; ctx.font = "13px sans-serif";
  if (last) {
    const p = last.path[last.n - 1], tilt = last.L.tilt_deg;
    ctx.fillText(tilt ? `cup tilt ${tilt[last.n - 1].toFixed(0)}°` : `tool height ${(100 * p[2]).toFixed(0)} cm`, 10, 20);
  }
  ctx.fillStyle = "#444"; ctx.font = "12px sans-serif";
  const J = scene.joystick.labels;
  ctx.fillText(`stick → ${J[0]}, ↑ ${J[1]} (up to ${(100 * scene.joystick.speed).toFixed(0)} cm/s)`, 10, H - 10);
  ctx.textAlign = "right";
  ctx.fillText(robot ? "3-D view" : "3-D view (loading the robot…)", W - 10, 20);
  ctx.textAlign = "left";
  status.draw_ms = performance.now() - t0;
}

// The tool's position (panda_grasptarget, metres) of joint angles q in the loaded URDF: the
// tests check it against the server's path, i.e. that the view shows the task's kinematics.
function toolPosition(q) {
  if (!robot) return null;
  JOINTS.forEach((name, i) => robot.setJointValue(name, q[i]));
  robot.updateMatrixWorld(true);
  const p = new THREE.Vector3();
  robot.links.panda_grasptarget.getWorldPosition(p);
  return [p.x, p.y, p.z];
}

window.Arm3D = { status, load: loadRobot, toolPosition };
window.Renderers.register("arm-3d", { draw });
