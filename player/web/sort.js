// The prefix scan and the stable LSD radix sort (4 bits a pass: count, scan, scatter), encoded as
// player/gpu/scan.py and player/gpu/sort.py encode them, on the same stage shaders.
import { runKernel } from "./gpu.js";

export class PrefixScan {
  constructor(kernels, workgroup, items) {
    const c = { WORKGROUP: workgroup, ITEMS: items };
    this.reduce = kernels.get("scan_reduce", c);
    this.top = kernels.get("scan_top", c);
    this.add = kernels.get("scan_add", c);
    this.block = workgroup * items;
    this.noSlot = kernels.manifest.constants.NO_SLOT;
  }

  numBlocks(length) { return Math.ceil(length / this.block); }

  blockSumsBytes(length) { return 4 * Math.max(1, this.numBlocks(length)); }

  // data: [>= length] u32, scanned in place; the total goes to counters[totalSlot].
  encode(pass, arena, binds, data, blockSums, counters, length, totalSlot = this.noSlot) {
    const off = arena.add({ length, total_slot: totalSlot });
    const nb = this.numBlocks(length);
    runKernel(pass, binds, this.reduce, nb, off, { params: arena.buffer, data, block_sums: blockSums });
    runKernel(pass, binds, this.top, 1, off, { params: arena.buffer, block_sums: blockSums, counters });
    runKernel(pass, binds, this.add, nb, off, { params: arena.buffer, block_sums: blockSums, data });
  }
}

export class RadixSort {
  constructor(kernels, withValues, workgroup, items, scan) {
    const c = { WORKGROUP: workgroup, ITEMS: items };
    this.count = kernels.get("sort_count", c);
    this.scatter = kernels.get("sort_scatter", { WITH_VALUES: withValues, ...c });
    this.scan = scan;
    this.block = workgroup * items;
    this.bits = kernels.manifest.constants.RADIX_BITS;
    this.noSlot = kernels.manifest.constants.NO_SLOT;
  }

  numBlocks(length) { return Math.max(1, Math.ceil(length / this.block)); }

  histogramBytes(length) { return 4 * 16 * this.numBlocks(length); }

  // Sort the first min(length, counters[countSlot]) entries on bits [shift, shift + 4 passes);
  // -> [keys, values]: the input buffers after an even number of passes, the tmp ones after odd.
  encode(pass, arena, binds, { keys, values, keysTmp, valuesTmp, histogram, blockSums, counters, length,
                               countSlot = this.noSlot, shift = 0, passes = 8 }) {
    const nb = this.numBlocks(length);
    let src = [keys, values], dst = [keysTmp, valuesTmp];
    for (let p = 0; p < passes; p++) {
      const off = arena.add({ length, count_slot: countSlot, shift: shift + this.bits * p, num_blocks: nb });
      runKernel(pass, binds, this.count, nb, off, { params: arena.buffer, counters, keys: src[0], histogram });
      this.scan.encode(pass, arena, binds, histogram, blockSums, counters, 16 * nb);
      runKernel(pass, binds, this.scatter, nb, off, {
        params: arena.buffer, counters, keys_in: src[0], values_in: src[1], histogram,
        keys_out: dst[0], values_out: dst[1] });
      [src, dst] = [dst, src];
    }
    return src;
  }
}
