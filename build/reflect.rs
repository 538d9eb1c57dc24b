//! SPIR-V reflection for the kernel table: each module's bindings (set, binding, name, kind,
//! readonly), push-constant block (size and struct), specialisation constants, local size and
//! the member offsets of every named struct, read from its names and decorations (rspirv).

use std::collections::HashMap;

use rspirv::dr::{Instruction, Module, Operand};
use rspirv::spirv::{Decoration, Op, StorageClass};

#[derive(Default)]
pub struct Reflection {
    pub bindings: Vec<(u32, u32, String, &'static str, bool)>,
    pub push_size: u32,
    pub local_size: [u32; 3],
    pub structs: Vec<StructRow>,
    /// Specialisation constants: (name, SpecId).
    pub spec_constants: Vec<(String, u32)>,
    /// The struct type the push-constant block holds (`Push_ { X pc; }` → `X`).
    pub push_struct: Option<String>,
}

/// The module-level part of a SPIR-V module that reflection reads (header, names, decorations,
/// types, globals — everything before the first OpFunction), without the instructions that
/// rspirv 0.12's grammar does not know (OpTypeCooperativeMatrixKHR) and without the source text
/// and line instructions of the debug information (an older glslang cuts the source text into
/// pieces that need not be whole UTF-8, which rspirv refuses). The module itself is validated
/// whole by `spirv_val`.
fn reflection_words(words: &[u32]) -> Vec<u32> {
    const OP_FUNCTION: u32 = 54;
    const OP_TYPE_COOPERATIVE_MATRIX_KHR: u32 = 4456;
    // OpSourceContinued, OpSource, OpSourceExtension, OpString, OpLine, OpModuleProcessed.
    const DEBUG_SOURCE: [u32; 6] = [2, 3, 4, 7, 8, 330];
    let mut out = words[..5.min(words.len())].to_vec();
    let mut i = 5;
    while i < words.len() {
        let (len, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
        if len == 0 || op == OP_FUNCTION {
            break;
        }
        if op != OP_TYPE_COOPERATIVE_MATRIX_KHR && !DEBUG_SOURCE.contains(&op) {
            out.extend_from_slice(&words[i..(i + len).min(words.len())]);
        }
        i += len;
    }
    out
}

/// The decorations of an id (or a struct member) with their first literal.
type Decorations = Vec<(Decoration, Option<u32>)>;

/// A module's names and decorations by id, and its types and constants by result id.
struct Spirv<'m> {
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    decos: HashMap<u32, Decorations>,
    member_decos: HashMap<(u32, u32), Decorations>,
    types: HashMap<u32, &'m Instruction>,
}

impl<'m> Spirv<'m> {
    fn new(module: &'m Module) -> Self {
        let mut names: HashMap<u32, String> = HashMap::new();
        let mut member_names: HashMap<(u32, u32), String> = HashMap::new();
        for i in &module.debug_names {
            match i.class.opcode {
                Op::Name => {
                    if let (Operand::IdRef(id), Operand::LiteralString(s)) =
                        (&i.operands[0], &i.operands[1])
                    {
                        names.insert(*id, s.clone());
                    }
                }
                Op::MemberName => {
                    if let (
                        Operand::IdRef(id),
                        Operand::LiteralBit32(m),
                        Operand::LiteralString(s),
                    ) = (&i.operands[0], &i.operands[1], &i.operands[2])
                    {
                        member_names.insert((*id, *m), s.clone());
                    }
                }
                _ => {}
            }
        }
        let mut decos: HashMap<u32, Decorations> = HashMap::new();
        let mut member_decos: HashMap<(u32, u32), Decorations> = HashMap::new();
        for i in &module.annotations {
            let lit = |k: usize| match i.operands.get(k) {
                Some(Operand::LiteralBit32(v)) => Some(*v),
                _ => None,
            };
            match i.class.opcode {
                Op::Decorate => {
                    if let (Operand::IdRef(id), Operand::Decoration(d)) =
                        (&i.operands[0], &i.operands[1])
                    {
                        decos.entry(*id).or_default().push((*d, lit(2)));
                    }
                }
                Op::MemberDecorate => {
                    if let (Operand::IdRef(id), Operand::LiteralBit32(m), Operand::Decoration(d)) =
                        (&i.operands[0], &i.operands[1], &i.operands[2])
                    {
                        member_decos
                            .entry((*id, *m))
                            .or_default()
                            .push((*d, lit(3)));
                    }
                }
                _ => {}
            }
        }
        let types: HashMap<u32, &Instruction> = module
            .types_global_values
            .iter()
            .filter_map(|i| i.result_id.map(|id| (id, i)))
            .collect();
        Self {
            names,
            member_names,
            decos,
            member_decos,
            types,
        }
    }

    fn deco(&self, id: u32, d: Decoration) -> Option<u32> {
        self.decos
            .get(&id)
            .and_then(|v| v.iter().find(|(x, _)| *x == d).map(|(_, v)| v.unwrap_or(1)))
    }

    fn mdeco(&self, id: u32, m: u32, d: Decoration) -> Option<u32> {
        self.member_decos
            .get(&(id, m))
            .and_then(|v| v.iter().find(|(x, _)| *x == d).map(|(_, v)| v.unwrap_or(1)))
    }

    fn constant(&self, id: u32) -> Option<u32> {
        self.types
            .get(&id)
            .and_then(|i| match (i.class.opcode, i.operands.first()) {
                (Op::Constant | Op::SpecConstant, Some(Operand::LiteralBit32(v))) => Some(*v),
                _ => None,
            })
    }

    /// Byte extent of a type under its explicit layout decorations.
    fn size_of(&self, id: u32) -> u32 {
        let Some(t) = self.types.get(&id) else {
            return 0;
        };
        let id_op = |k: usize| match t.operands.get(k) {
            Some(Operand::IdRef(v)) => *v,
            _ => 0,
        };
        match t.class.opcode {
            Op::TypeInt | Op::TypeFloat => match t.operands.first() {
                Some(Operand::LiteralBit32(w)) => w / 8,
                _ => 4,
            },
            Op::TypeBool => 4,
            Op::TypeVector => {
                let n = match t.operands.get(1) {
                    Some(Operand::LiteralBit32(n)) => *n,
                    _ => 1,
                };
                n * self.size_of(id_op(0))
            }
            Op::TypeArray => {
                let stride = self
                    .deco(id, Decoration::ArrayStride)
                    .unwrap_or_else(|| self.size_of(id_op(0)));
                stride * self.constant(id_op(1)).unwrap_or(0)
            }
            Op::TypeRuntimeArray => 0,
            Op::TypeStruct => (0..t.operands.len() as u32)
                .map(|m| {
                    let mt = match &t.operands[m as usize] {
                        Operand::IdRef(v) => *v,
                        _ => 0,
                    };
                    self.mdeco(id, m, Decoration::Offset).unwrap_or(0) + self.size_of(mt)
                })
                .max()
                .unwrap_or(0),
            _ => 0,
        }
    }

    /// A named struct whose every member has a name and an offset: (name, extent, members).
    fn named_struct(&self, i: &Instruction) -> Option<StructRow> {
        let id = i.result_id.expect("struct has an id");
        let name = self.names.get(&id).filter(|n| !n.is_empty())?;
        let members: Vec<(String, u32)> = (0..i.operands.len() as u32)
            .filter_map(|m| {
                Some((
                    self.member_names.get(&(id, m))?.clone(),
                    self.mdeco(id, m, Decoration::Offset)?,
                ))
            })
            .collect();
        (members.len() == i.operands.len()).then(|| (name.clone(), self.size_of(id), members))
    }

    /// A variable's push-constant block or buffer binding, into `r`.
    fn variable(&self, i: &Instruction, r: &mut Reflection) -> Result<(), String> {
        let Some(Operand::StorageClass(sc)) = i.operands.first() else {
            return Ok(());
        };
        let var = i.result_id.expect("variable has an id");
        let ptr = self
            .types
            .get(&i.result_type.expect("variable has a type"))
            .expect("pointer type");
        let pointee = match ptr.operands.get(1) {
            Some(Operand::IdRef(v)) => *v,
            _ => return Ok(()),
        };
        match sc {
            StorageClass::PushConstant => {
                r.push_size = self.size_of(pointee);
                r.push_struct = self
                    .types
                    .get(&pointee)
                    .and_then(|st| match st.operands.first() {
                        Some(Operand::IdRef(member)) => self.names.get(member).cloned(),
                        _ => None,
                    })
                    .filter(|n| !n.is_empty());
            }
            StorageClass::StorageBuffer | StorageClass::Uniform => {
                let st = self.types.get(&pointee).expect("block type");
                let n_members = st.operands.len() as u32;
                let readonly = self.deco(var, Decoration::NonWritable).is_some()
                    || (0..n_members)
                        .all(|m| self.mdeco(pointee, m, Decoration::NonWritable).is_some());
                let kind = if *sc == StorageClass::Uniform
                    && self.deco(pointee, Decoration::BufferBlock).is_none()
                {
                    "Uniform"
                } else {
                    "Storage"
                };
                let name = self
                    .names
                    .get(&var)
                    .filter(|n| !n.is_empty())
                    .or_else(|| self.names.get(&pointee))
                    .cloned()
                    .unwrap_or_default();
                let set = self.deco(var, Decoration::DescriptorSet).unwrap_or(0);
                let binding = self
                    .deco(var, Decoration::Binding)
                    .ok_or_else(|| format!("buffer `{name}` has no binding"))?;
                r.bindings.push((set, binding, name, kind, readonly));
            }
            _ => {}
        }
        Ok(())
    }

    /// The workgroup size an execution mode states (literal, or by constant ids).
    fn local_size(&self, i: &Instruction) -> Option<[u32; 3]> {
        let Some(Operand::ExecutionMode(m)) = i.operands.get(1) else {
            return None;
        };
        let lits: Vec<u32> = i.operands[2..]
            .iter()
            .filter_map(|o| match o {
                Operand::LiteralBit32(v) => Some(*v),
                _ => None,
            })
            .collect();
        let ids: Vec<u32> = i.operands[2..]
            .iter()
            .filter_map(|o| match o {
                Operand::IdRef(v) => Some(*v),
                _ => None,
            })
            .collect();
        match m {
            rspirv::spirv::ExecutionMode::LocalSize if lits.len() == 3 => {
                Some([lits[0], lits[1], lits[2]])
            }
            rspirv::spirv::ExecutionMode::LocalSizeId if ids.len() == 3 => {
                Some([ids[0], ids[1], ids[2]].map(|id| self.constant(id).unwrap_or(0)))
            }
            _ => None,
        }
    }
}

/// A struct's name, byte extent and (member, offset) list.
type StructRow = (String, u32, Vec<(String, u32)>);

pub fn reflect(words: &[u32]) -> Result<Reflection, String> {
    let words = reflection_words(words);
    let module: Module = rspirv::dr::load_words(&words).map_err(|e| e.to_string())?;
    let spv = Spirv::new(&module);
    let mut r = Reflection::default();
    for i in &module.types_global_values {
        if i.class.opcode == Op::TypeStruct {
            if let Some(row) = spv.named_struct(i) {
                r.structs.push(row);
            }
        }
        if i.class.opcode == Op::Variable {
            spv.variable(i, &mut r)?;
        }
    }
    r.bindings.sort_by_key(|b| (b.0, b.1));
    for i in &module.types_global_values {
        if matches!(
            i.class.opcode,
            Op::SpecConstant | Op::SpecConstantTrue | Op::SpecConstantFalse
        ) {
            let id = i.result_id.expect("constant has an id");
            if let Some(spec_id) = spv.deco(id, Decoration::SpecId) {
                let name = spv
                    .names
                    .get(&id)
                    .filter(|n| !n.is_empty())
                    .ok_or_else(|| format!("specialisation constant {spec_id} has no name"))?;
                r.spec_constants.push((name.clone(), spec_id));
            }
        }
    }
    r.spec_constants.sort_by_key(|c| c.1);
    for i in &module.execution_modes {
        if let Some(size) = spv.local_size(i) {
            r.local_size = size;
        }
    }
    Ok(r)
}
