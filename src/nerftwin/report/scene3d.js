// The report's 3D view: reads the JSON in #scene3d-data (layers of points, line segments and triangles, positions as
// base64 little-endian float32, colours as base64 uint8 RGB) and draws it with three.js (inlined before this script).
// Drag to turn, scroll to zoom, right-drag to pan; one checkbox per layer. Nothing is fetched.
(() => {
  'use strict';
  const root = document.getElementById('scene3d');
  const dataNode = document.getElementById('scene3d-data');
  if (!root || !dataNode || typeof THREE === 'undefined') return;
  const data = JSON.parse(dataNode.textContent);
  const holder = root.querySelector('.scene3d-canvas');
  const panel = root.querySelector('.scene3d-layers');
  const status = root.querySelector('.scene3d-status');
  const HEIGHT = 560;

  const bytes = (b64) => {
    const text = atob(b64);
    const out = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) out[i] = text.charCodeAt(i);
    return out;
  };
  const floats = (b64) => {
    const raw = bytes(b64);
    return new Float32Array(raw.buffer, 0, raw.length / 4);
  };
  // three.js shades in linear light and writes sRGB: colours from the files are sRGB.
  const LINEAR = new Float32Array(256);
  for (let v = 0; v < 256; v++) {
    const c = v / 255;
    LINEAR[v] = c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4);
  }
  const vertexColours = (layer, n) => {
    const out = new Float32Array(n * 3);
    const rgb = layer.colours ? bytes(layer.colours) : null;
    for (let i = 0; i < n * 3; i++) out[i] = LINEAR[rgb ? rgb[i] : layer.colour[i % 3]];
    return out;
  };

  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true });
  } catch (error) {
    status.textContent = 'This browser cannot draw WebGL, so the 3D view is off; the pictures below show the scene.';
    return;
  }
  const width = () => Math.max(320, holder.clientWidth);
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(width(), HEIGHT);
  renderer.setClearColor(0xf6f8fb, 1);
  holder.appendChild(renderer.domElement);

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(50, width() / HEIGHT, data.radius * 0.002, data.radius * 100);
  camera.up.set(...data.up);
  camera.position.set(...data.eye);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  controls.target.set(...data.centre);
  controls.update();
  controls.saveState();
  scene.add(new THREE.AmbientLight(0xffffff, 0.6));
  const headlight = new THREE.DirectionalLight(0xffffff, 1.8);
  scene.add(headlight, headlight.target);

  const drawn = {};
  const boxes = {};
  const draw = () => {
    headlight.position.copy(camera.position);
    headlight.target.position.copy(controls.target);
    renderer.render(scene, camera);
  };
  for (const layer of data.layers) {
    const positions = floats(layer.positions);
    const n = positions.length / 3;
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
    geometry.setAttribute('color', new THREE.Float32BufferAttribute(vertexColours(layer, n), 3));
    let thing;
    if (layer.kind === 'points') {
      const material = new THREE.PointsMaterial({ size: layer.size, sizeAttenuation: false, vertexColors: true });
      thing = new THREE.Points(geometry, material);
    } else if (layer.kind === 'lines') {
      thing = new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ vertexColors: true }));
    } else {
      geometry.computeVertexNormals();
      const material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });
      thing = new THREE.Mesh(geometry, material);
    }
    thing.visible = layer.visible;
    scene.add(thing);
    drawn[layer.name] = thing;

    const label = document.createElement('label');
    const box = document.createElement('input');
    box.type = 'checkbox';
    box.checked = layer.visible;
    box.dataset.layer = layer.name;
    box.addEventListener('change', () => {
      thing.visible = box.checked;
      draw();
    });
    const swatch = document.createElement('span');
    swatch.className = 'swatch';
    swatch.style.background = layer.swatch;
    const count = document.createElement('small');
    count.textContent = layer.label;
    label.append(box, swatch, document.createTextNode(layer.name), count);
    panel.appendChild(label);
    boxes[layer.name] = box;
  }
  const reset = document.createElement('button');
  reset.type = 'button';
  reset.textContent = 'reset view';
  reset.addEventListener('click', () => {
    controls.reset();
    draw();
  });
  panel.appendChild(reset);

  controls.addEventListener('change', draw);
  window.addEventListener('resize', () => {
    camera.aspect = width() / HEIGHT;
    camera.updateProjectionMatrix();
    renderer.setSize(width(), HEIGHT);
    draw();
  });
  draw();
  status.textContent = 'Drag to turn, scroll to zoom, right-drag to pan; the boxes show and hide each layer.';

  const pixels = () => {
    draw();
    const gl = renderer.getContext();
    const out = new Uint8Array(gl.drawingBufferWidth * gl.drawingBufferHeight * 4);
    gl.readPixels(0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight, gl.RGBA, gl.UNSIGNED_BYTE, out);
    return out;
  };
  // For tests and the console: the layers, their visibility, and how many pixels the visible ones cover.
  window.nerftwinScene3d = {
    layers: () => data.layers.map((layer) => [layer.name, drawn[layer.name].visible]),
    setVisible: (name, visible) => {
      boxes[name].checked = visible;
      drawn[name].visible = visible;
      draw();
    },
    coveredPixels: () => {
      const shown = Object.keys(drawn).filter((name) => drawn[name].visible);
      shown.forEach((name) => { drawn[name].visible = false; });
      const empty = pixels();
      shown.forEach((name) => { drawn[name].visible = true; });
      const full = pixels();
      let covered = 0;
      for (let i = 0; i < full.length; i += 4) {
        if (Math.abs(full[i] - empty[i]) + Math.abs(full[i + 1] - empty[i + 1]) + Math.abs(full[i + 2] - empty[i + 2]) > 12) {
          covered++;
        }
      }
      return covered;
    },
  };
})();
