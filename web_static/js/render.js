// Drawing Overcooked states on a canvas from the sprite atlases (spec server-and-study §3).
// Pure functions of (layout, state); used by the play page and the replay viewer.

const ATLASES = ['terrain', 'chefs', 'objects', 'soups'];
const TERRAIN_FRAME = { ' ': 'floor', X: 'counter', P: 'pot', O: 'onions', T: 'tomatoes', D: 'dishes', S: 'serve' };

function loadImage(url) {
  return new Promise((resolve, reject) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => reject(new Error(`cannot load ${url}`));
    img.src = url;
  });
}

// Loads the four atlases; frames are looked up by logical name (file name without .png) and
// clipped to their image (four soup frames run one row past it).
export async function loadSprites(base = '/static/sprites') {
  const sprites = {};
  await Promise.all(ATLASES.map(async (name) => {
    const [meta, image] = await Promise.all([
      fetch(`${base}/${name}.json`).then((r) => r.json()),
      loadImage(`${base}/${name}.png`), // meta.image says spritesheet.png: ignore it
    ]);
    const list = meta.frames
      ? Object.entries(meta.frames).map(([key, f]) => [key, f.frame])
      : meta.textures[0].frames.map((f) => [f.filename, f.frame]);
    const frames = new Map();
    for (const [key, r] of list) {
      const w = Math.min(r.w, image.width - r.x);
      const h = Math.min(r.h, image.height - r.y);
      frames.set(key.replace(/\.png$/, ''), { x: r.x, y: r.y, w, h });
    }
    sprites[name] = { image, frames };
  }));
  return sprites;
}

function frame(sprites, atlas, name) {
  const f = sprites[atlas].frames.get(name);
  if (!f) throw new Error(`no frame ${atlas}/${name}`);
  return f;
}

// Draws a frame at tile (x, y), unscaled relative to the 15-px grid (a clipped frame keeps its
// remaining rows at the tile's top-left).
function blit(ctx, sprites, atlas, name, px, py, scale) {
  const f = frame(sprites, atlas, name);
  ctx.drawImage(sprites[atlas].image, f.x, f.y, f.w, f.h, px, py, f.w * scale, f.h * scale);
}

export const DIRS = { '0,-1': 'NORTH', '0,1': 'SOUTH', '1,0': 'EAST', '-1,0': 'WEST' };

export function soupCounts(soup) {
  const ings = soup._ingredients ? soup._ingredients.map((i) => i.name) : (soup.ingredients || []);
  let onions = 0;
  let tomatoes = 0;
  for (const n of ings) {
    if (n === 'onion') onions += 1;
    else if (n === 'tomato') tomatoes += 1;
  }
  return { onions, tomatoes };
}

export function soupFrame(status, onions, tomatoes) {
  return `soup_${status}_tomato_${tomatoes}_onion_${onions}`;
}

// The chef body frame for a player dict.
export function chefBody(player) {
  const dir = DIRS[player.orientation.join(',')];
  const held = player.held_object;
  if (!held) return dir;
  if (held.name === 'soup') return soupCounts(held).onions > 0 ? `${dir}-soup-onion` : `${dir}-soup-tomato`;
  return `${dir}-${held.name}`;
}

export function objectFrame(obj, terrain) {
  if (obj.name !== 'soup') return ['objects', obj.name];
  const [x, y] = obj.position;
  const { onions, tomatoes } = soupCounts(obj);
  if (terrain[y][x] === 'P') return ['soups', soupFrame(obj.is_ready ? 'cooked' : 'idle', onions, tomatoes)];
  return ['soups', soupFrame('done', onions, tomatoes)];
}

export class BoardRenderer {
  // layout: {terrain, width, height}; colors: hat colour per seat.
  constructor(canvas, sprites, layout, colors) {
    this.canvas = canvas;
    this.sprites = sprites;
    this.layout = layout;
    this.colors = colors;
    this.scale = 5;
    this.terrainCanvas = null;
  }

  // Largest integer factor 3..8 of 15 px that fits (maxW, maxH) CSS pixels.
  fit(maxW, maxH) {
    let s = 3;
    for (let k = 8; k >= 3; k -= 1) {
      if (15 * k * this.layout.width <= maxW && 15 * k * this.layout.height <= maxH) { s = k; break; }
    }
    this.setScale(s);
  }

  setScale(scale) {
    this.scale = scale;
    const dpr = window.devicePixelRatio || 1;
    const w = 15 * scale * this.layout.width;
    const h = 15 * scale * this.layout.height;
    this.canvas.style.width = `${w}px`;
    this.canvas.style.height = `${h}px`;
    this.canvas.width = Math.round(w * dpr);
    this.canvas.height = Math.round(h * dpr);
    this.dpr = dpr;
    this.terrainCanvas = null;
  }

  drawTerrain() {
    const c = document.createElement('canvas');
    const t = 15 * this.scale;
    c.width = t * this.layout.width;
    c.height = t * this.layout.height;
    const ctx = c.getContext('2d');
    ctx.imageSmoothingEnabled = false;
    this.layout.terrain.forEach((row, y) => row.forEach((cell, x) => {
      blit(ctx, this.sprites, 'terrain', TERRAIN_FRAME[cell] || 'floor', x * t, y * t, this.scale);
    }));
    this.terrainCanvas = c;
  }

  // Draws `state`; `chefPos` optionally overrides chef positions (tweening), in tiles.
  draw(state, chefPos = null, overlays = {}) {
    if (!this.terrainCanvas) this.drawTerrain();
    const ctx = this.canvas.getContext('2d');
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.imageSmoothingEnabled = false;
    const t = 15 * this.scale;
    ctx.drawImage(this.terrainCanvas, 0, 0);
    for (const obj of state.objects) {
      const [atlas, name] = objectFrame(obj, this.layout.terrain);
      blit(ctx, this.sprites, atlas, name, obj.position[0] * t, obj.position[1] * t, this.scale);
    }
    state.players.forEach((p, i) => {
      const [x, y] = chefPos ? chefPos[i] : p.position;
      const dir = DIRS[p.orientation.join(',')];
      blit(ctx, this.sprites, 'chefs', chefBody(p), x * t, y * t, this.scale);
      blit(ctx, this.sprites, 'chefs', `${dir}-${this.colors[i] || 'blue'}hat`, x * t, y * t, this.scale);
    });
    // Cooking timers: the cooking tick in red near the bottom of the pot tile.
    ctx.font = `bold ${Math.round(0.3 * t)}px sans-serif`;
    ctx.textAlign = 'center';
    ctx.textBaseline = 'alphabetic';
    ctx.fillStyle = 'red';
    for (const obj of state.objects) {
      if (obj.name !== 'soup' || !(obj.cooking_tick >= 0)) continue;
      const [x, y] = obj.position;
      if (this.layout.terrain[y][x] !== 'P') continue;
      ctx.fillText(String(obj.cooking_tick), (x + 0.5) * t, (y + 0.9) * t);
    }
    if (overlays.marker !== undefined && overlays.marker !== null) {
      const p = state.players[overlays.marker];
      const [x, y] = chefPos ? chefPos[overlays.marker] : p.position;
      ctx.fillStyle = '#ffeb3b';
      ctx.beginPath();
      ctx.moveTo((x + 0.5) * t, y * t + 0.02 * t);
      ctx.lineTo((x + 0.35) * t, y * t - 0.2 * t);
      ctx.lineTo((x + 0.65) * t, y * t - 0.2 * t);
      ctx.fill();
    }
    if (overlays.popup) {
      const { x, y, text } = overlays.popup;
      ctx.font = `bold ${Math.round(0.4 * t)}px sans-serif`;
      ctx.fillStyle = '#1b5e20';
      ctx.fillText(text, (x + 0.5) * t, (y + 0.4) * t);
    }
  }
}

// A small canvas with the icon of one order (soup_done_... of its ingredients).
export function orderIcon(sprites, ingredients, scale = 2) {
  let onions = 0;
  let tomatoes = 0;
  for (const n of ingredients) { if (n === 'onion') onions += 1; else tomatoes += 1; }
  const c = document.createElement('canvas');
  c.width = 15 * scale;
  c.height = 15 * scale;
  c.className = 'order-icon';
  const ctx = c.getContext('2d');
  ctx.imageSmoothingEnabled = false;
  blit(ctx, sprites, 'soups', soupFrame('done', onions, tomatoes), 0, 0, scale);
  return c;
}
